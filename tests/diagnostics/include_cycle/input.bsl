#include "a.bsl"
shader t() { radiance = color(u); }
