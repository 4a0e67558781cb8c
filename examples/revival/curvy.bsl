// Figure 9 / the revival scene of Tangled: curvy beams whose attenuation along the beam
// follows an artist's spline, with the fall-off towards the eye disabled (fe = 1).
// Each beam carries a 'hue' attribute from the beam file.
shader curvy(
    color warm = color(1.0, 0.75, 0.35) [[ string help = "colour at the beam's start" ]],
    color cool = color(0.35, 0.55, 1.0) [[ string help = "colour at the beam's end" ]],
    float brightness = 0.12 [[ interactive ]],
    attribute float hue = 0.5 [[ string help = "per-beam mix between warm and cool" ]],
)
{
    float s = v / length;
    fb = spline("monotone-cubic", s, 0.0, 0.0, 1.0, 0.8, 0.25, 0.0, 0.0)
         * mix(warm, cool, clamp(hue + 0.4 * s, 0, 1));
    fe = 1;
    ft = brightness * power * beam_kernel(u, radius);
    ff = sigma_s * inv_sin_theta;
}
