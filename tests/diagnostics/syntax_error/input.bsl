shader broken(float k = 1.0)
{
    float x = k * 2.0
    radiance = color(x);
}
