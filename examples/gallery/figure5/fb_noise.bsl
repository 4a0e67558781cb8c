// Figure 5: fb(v) = noise(v), noisy attenuation along the beam.
shader figure5_fb_noise(
    float frequency = 1 [[ string help = "noise frequency along the beam", float min = 0 ]],
)
{
    fb = noise(v * frequency);
}
