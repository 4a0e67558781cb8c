shader broken()
{
    float a = (1 + ;
    float b = 2 +* 3;
    radiance = color(a b);
}
