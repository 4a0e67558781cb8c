// Figure 4, fourth column: noisy attenuation along the beam.
//   fb(v) = |sin(noise(v))|
shader figure4_noisy(
    float frequency = 1 [[ string help = "noise frequency along the beam", float min = 0 ]],
)
{
    fb = abs(sin(noise(v * frequency)));
}
