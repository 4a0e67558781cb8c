shader t()
{
    float x = power;
    int i = 2.5;
    color c = beam_dir;
    radiance = color(x + float(i)) + c;
}
