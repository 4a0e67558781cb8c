// Figure 5: fb(v) = 2 + sin(2 v), a wave along the beam instead of its attenuation.
shader figure5_fb_wave(
    float frequency = 2 [[ string help = "waves per unit length / (2 pi)", float min = 0 ]],
)
{
    fb = 2 + sin(frequency * v);
}
