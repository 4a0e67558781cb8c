shader t()
{
    int big = 99999999999;
    int edge = 2147483648;
    int lowest = -2147483648;
    float huge = 1e39;
    float tiny = 1e-50;
    float largest = 3.4028234663852886e38;
    radiance = color(float(big + edge + lowest) + huge + tiny + largest);
}
