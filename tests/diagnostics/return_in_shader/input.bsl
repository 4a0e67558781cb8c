float f(float x)
{
    if (x > 0.5) return 1.0;
}

shader t()
{
    return 2.0;
}
