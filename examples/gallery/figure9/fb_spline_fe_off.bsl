// Figure 9: both edits of Figure 1 of the paper: attenuation along the beam from a colour
// spline, and no fall-off towards the eye.
shader figure9_fb_spline_fe_off()
{
    float t = clamp(v / length, 0, 1);
    fb = spline("monotone-cubic", t, color(1, 1, 1), color(1, 1, 1), color(1, 0.75, 0.45),
                color(0.9, 0.35, 0.3), color(0.35, 0.1, 0.3), color(0, 0, 0));
    fe = 1;
}
