shader t()
{
    float x = u;
    while (x < 1.0)
        x *= 2.0;
    radiance = color(x);
}
