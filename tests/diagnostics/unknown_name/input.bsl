shader fog(float density = 1.0)
{
    radiance = color(densty * u);
    ft = pwer;
}
