// Figure 5: ft(u) = sin^2(5 pi u), rings across the beam (u in radii; power / radius
// keeps the beam's power: the integral of sin^2 over [-radius, radius] is radius).
shader figure5_ft_rings(
    float rings = 5 [[ string help = "rings across the beam", float min = 0, float max = 20 ]],
)
{
    ft = power / radius * sin(rings * PI * u / radius)^2;
}
