float helper(float x)
{
    return x * missing;
}

shader t(float k = 1.0)
{
    float a = power;
    k = 3.0;
    radiance = color(helpr(a));
    radiance.w = 1.0;
    if (power) radiance = color(0);
}
