float down(float x)
{
    return x > 0.0 ? up(x - 1.0) : 0.0;
}

float up(float x)
{
    return down(x) + 1.0;
}

shader t()
{
    radiance = color(down(u));
}
