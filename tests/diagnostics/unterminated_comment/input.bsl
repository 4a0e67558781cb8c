shader t()
{
    /* the comment starts here
    radiance = color(u);
}
