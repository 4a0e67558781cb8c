shader t()
{
    radiance = power + beam_dir;
}
