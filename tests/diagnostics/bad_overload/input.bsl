shader t()
{
    radiance = color(mix(power, beam_dir, 0.5));
    radiance += color(smoothstep(0.0, power));
}
