shader t(float unused_param = 1.0)
{
    float u = 0.5;
    float spare = 2.0;
    ft = color(u);
    radiance = color(v);
}
