// Figure 5 of the paper: isolated procedural changes to three of the four processes.
//   ft(u) = sin^2(5 pi u)      rings across each beam (u normalised by the radius)
//   ff.r  = acos(cos theta)    the red channel's view dependence replaced (scaled by
//                              the physical ff so it stays in the same range)
//   fb(v) = noise(v)           noisy attenuation along the beam
shader figure5(
    float rings = 5 [[ string help = "rings across the beam", float min = 0, float max = 20,
                        float step = 0.5 ]],
    float noise_scale = 2 [[ string help = "noise frequency along the beam", float min = 0,
                              float max = 10, float step = 0.1 ]],
    float gain = 6 [[ string help = "overall gain", float min = 0, float max = 20,
                      float step = 0.1, interactive ]],
)
{
    ft = gain * power / radius * sin(rings * PI * u / radius)^2;
    ff.r = acos(cos_theta) * ff.g;
    fb = noise(v * noise_scale + hash(beamID) * 10);
}
