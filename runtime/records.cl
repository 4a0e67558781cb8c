/* The render kernel's beam records, made on the device: beamsl.renderer.opencl.pack_beams
 * (its BEAM_ROWS from binning.beam_wedges and the segment's set-up, in float64, then
 * float32) with the same operations in the same order, so the records are the host's bit
 * for bit (tests/test_device_binning.py).  Rows past BEAM_ROWS: the attributes' columns of
 * ``extra`` at ``extra_rows``; the rest (the pre-pass's values) zero.
 *
 * Built with binning.cl (its helpers and -D paddings) and -DREC_<name>=row for BEAM_ROWS. */

__kernel void bsl_pack_records(__global const float *start, __global const float *direction,
                               __global const float *length, __global const float *radius,
                               __global const float *power, __global const float *v0,
                               __global const float *total, __global const float *beam_start,
                               int n, int stride, __global const float *extra, int n_extra,
                               __global const int *extra_rows, __global float *out)
{
    int i = get_global_id(0);
    if (i >= n)
        return;
    double wx = (double)start[3 * i], wy = (double)start[3 * i + 1], wz = (double)start[3 * i + 2];
    float dx32 = direction[3 * i], dy32 = direction[3 * i + 1], dz32 = direction[3 * i + 2];
    double dx = (double)dx32, dy = (double)dy32, dz = (double)dz32;
    double len = (double)length[i];
    float r32 = radius[i];
    double r = (double)r32;
    double mx = wy * dz - wz * dy, my = wz * dx - wx * dz, mz = wx * dy - wy * dx;
    double m_len = BIN_SQRT(mx * mx + my * my + mz * mz);
    double ex = wx + dx * len, ey = wy + dy * len, ez = wz + dz * len;
    double far = bin_max(BIN_SQRT(wx * wx + wy * wy + wz * wz), BIN_SQRT(ex * ex + ey * ey + ez * ez));
    double rp = r * (1.0 + BIN_REL_PAD) + BIN_POS_PAD * far;
    double s = bin_clip(-(wx * dx + wy * dy + wz * dz), 0.0, len);
    double qx = wx + dx * s, qy = wy + dy * s, qz = wz + dz * s;
    double dmin = BIN_SQRT(qx * qx + qy * qy + qz * qz) - rp;
    int ok = dmin > 0.0 && m_len > 1e-9 * bin_max(far, 1e-300);
    double bound = ok ? rp / dmin * (1.0 + 1e-4) + 1e-6 : 2.0;
    double inv = m_len > 0.0 ? m_len : 1.0;
    __global float *rec = out + (long)i * stride;
    rec[REC_nx] = (float)(mx / inv);
    rec[REC_ny] = (float)(my / inv);
    rec[REC_nz] = (float)(mz / inv);
    rec[REC_nsin] = (float)bin_min(bound, 2.0);
    rec[REC_dx] = dx32;
    rec[REC_dy] = dy32;
    rec[REC_dz] = dz32;
    rec[REC_len] = length[i];
    rec[REC_mx] = (float)mx;
    rec[REC_my] = (float)my;
    rec[REC_mz] = (float)mz;
    rec[REC_dw] = (float)(dx * wx + dy * wy + dz * wz);
    rec[REC_r] = r32;
    rec[REC_ir] = 1.0f / r32;
    rec[REC_ml] = (float)m_len;
    rec[REC_pr] = power[3 * i];
    rec[REC_pg] = power[3 * i + 1];
    rec[REC_pb] = power[3 * i + 2];
    rec[REC_v0] = v0[i];
    rec[REC_total] = total[i];
    rec[REC_bx] = beam_start[3 * i];
    rec[REC_by] = beam_start[3 * i + 1];
    rec[REC_bz] = beam_start[3 * i + 2];
    for (int j = REC_ROWS; j < stride; j++)
        rec[j] = 0.0f;
    for (int j = 0; j < n_extra; j++)
        rec[extra_rows[j]] = extra[(long)i * n_extra + j];
}
