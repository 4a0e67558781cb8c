// Figure 9 (and Figure 1's look): attenuation along the beam from a colour spline over
// the beam's length instead of exp(-sigma_t v).
shader figure9_fb_spline(
    float reach = 1 [[ string help = "fraction of the beam the spline spans", float min = 0.05,
                       float max = 1 ]],
)
{
    float t = clamp(v / (reach * length), 0, 1);
    fb = spline("monotone-cubic", t, color(1, 1, 1), color(1, 1, 1), color(1, 0.75, 0.45),
                color(0.9, 0.35, 0.3), color(0.35, 0.1, 0.3), color(0, 0, 0));
}
