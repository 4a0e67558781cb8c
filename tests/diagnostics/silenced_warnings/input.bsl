shader t(float unused_param = 1.0)
{
    float spare = 2.0;
    float u = 1.0;
    radiance = color(v + u);
}
