// The revival scene's look: attenuation along each beam follows an artist's spline, the
// colour shifts from warm to cool along it, and there is no fall-off towards the eye.
shader fill(
    color warm = color(1.0, 0.75, 0.35),
    color cool = color(0.35, 0.55, 1.0),
    float brightness = 0.07 [[ interactive ]],
    attribute float hue = 0.5,
)
{
    float f = v / length;
    fb = spline("monotone-cubic", f, 0.0, 0.3, 1.0, 0.8, 0.35, 0.1, 0.1)
         * mix(warm, cool, clamp(hue * 0.5 + 0.5 * f, 0, 1));
    fe = 1;
    ft = brightness * power * beam_kernel(u, radius);
    ff = sigma_s * inv_sin_theta;
}
