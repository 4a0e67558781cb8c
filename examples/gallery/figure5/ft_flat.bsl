// Figure 5: ft(u) = 1, flat across the beam (scaled to the physical kernel's integral,
// power / (2 radius), so the beam keeps its power).
shader figure5_ft_flat()
{
    ft = power / (2 * radius);
}
