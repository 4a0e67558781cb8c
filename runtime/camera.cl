/* beamsl runtime: pinhole camera rays of docs/geometry.md (beamsl/renderer/camera.py is the reference).
 * The basis (forward f, right r, true up t), k = tan(fov/2) and the aspect W/H are uniform;
 * pixel coordinates vary per lane (py = 0 is the top row).
 */
#ifndef BSL_CAMERA_CL
#define BSL_CAMERA_CL

typedef struct { vfloat x, y, z; } BslDir;

/* Unit direction through the centre of pixel (px, py). */
BslDir bsl_camera_ray(float fx, float fy, float fz, float rx, float ry, float rz,
                      float tx, float ty, float tz, float tan_half_fov, float aspect,
                      float width, float height, vfloat px, vfloat py)
{
    vfloat x = (2.0f * (px + 0.5f) / width - 1.0f) * (tan_half_fov * aspect);
    vfloat y = (1.0f - 2.0f * (py + 0.5f) / height) * tan_half_fov;
    vfloat dx = fx + x * rx + y * tx;
    vfloat dy = fy + x * ry + y * ty;
    vfloat dz = fz + x * rz + y * tz;
    vfloat inv = BSL_VRSQRT_NR(dx * dx + dy * dy + dz * dz);
    BslDir d;
    d.x = dx * inv;
    d.y = dy * inv;
    d.z = dz * inv;
    return d;
}

/* Where each ray enters the box [lo, hi] (camera-relative): 0 from inside, the box's
 * distance from outside (and from past a box the ray misses: no sample lies in it). */
vfloat bsl_box_entry(BslDir a, float x0, float y0, float z0, float x1, float y1, float z1)
{
    vfloat t = VF(0.0f);
    vfloat ix = VF(1.0f) / a.x, iy = VF(1.0f) / a.y, iz = VF(1.0f) / a.z;
    t = fmax(t, fmin(x0 * ix, x1 * ix));
    t = fmax(t, fmin(y0 * iy, y1 * iy));
    t = fmax(t, fmin(z0 * iz, z1 * iz));
    return t;
}

/* Ray end for a camera-space Z depth: depth / dot(dir, f). */
vfloat bsl_camera_tmax(BslDir a, float fx, float fy, float fz, vfloat depth)
{
    return depth / (a.x * fx + a.y * fy + a.z * fz);
}

#endif
