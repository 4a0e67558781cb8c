#include "lib.bsl"

shader t()
{
    radiance = color(falloff(u));
}
