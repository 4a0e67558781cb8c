// The torch's beams: the chains' per-vertex power already fades them, so no attenuation
// along the beam (fb = 1); smoke is seen less through the medium and scatters forward.
shader torch(
    float glow = 1.0 [[ interactive ]],
    attribute float smoke = 0 [[ string help = "from the generators: 0 fire, 1 smoke" ]],
)
{
    fb = 1;
    ft *= glow * (1 + 2 * (1 - smoke));
    ff = mix(ff, sigma_s * phase_hg(cos_theta, 0.5) * inv_sin_theta, smoke);
}
