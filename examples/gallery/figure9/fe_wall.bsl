// Figure 9 (the keyhole shot's choice): physical attenuation along the beams, but the
// medium is clear up to a distance from the eye and falls off fast beyond it.
shader figure9_fe_wall(
    float clear = 5 [[ string help = "distance from the eye with no fall-off",
                         float min = 0, float max = 20 ]],
    float steep = 8 [[ string help = "fall-off rate beyond it, in sigma_t", float min = 0 ]],
)
{
    fe = exp(-steep * sigma_t * max(z - clear, 0));
}
