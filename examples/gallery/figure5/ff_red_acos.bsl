// Figure 5: ff(theta).red = acos(cos theta) = theta, red brightens towards back-scattering
// (scaled so that side-on, theta = 90 degrees, it is the physical value); green and blue
// stay physical.
shader figure5_ff_red_acos()
{
    ff.r = sigma_s.r * phase(0.0) * acos(cos_theta) / HALF_PI;
}
