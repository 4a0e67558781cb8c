shader t(float gain = 1.0)
{
    gain = gain * 2.0;
    radiance = color(gain * u);
}
