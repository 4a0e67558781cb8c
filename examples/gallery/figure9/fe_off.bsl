// Figure 9 (Figure 1 of the paper turned it off): no fall-off towards the eye.
shader figure9_fe_off()
{
    fe = 1;
}
