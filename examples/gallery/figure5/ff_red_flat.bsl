// Figure 5: ff(theta).red = 1, red scatters the same way at every angle (scaled to the
// physical value seen side-on, sigma_s rho(90 degrees)); green and blue stay physical.
shader figure5_ff_red_flat()
{
    ff.r = sigma_s.r * phase(0.0);
}
