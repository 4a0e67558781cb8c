// helper functions
float falloff(float x)
{
    return exp(-x * sigma);
}
