shader t()
{
    radiance = tex("ramp.png, u);
}
