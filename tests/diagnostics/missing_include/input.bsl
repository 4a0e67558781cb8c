#include "nowhere.bsl"
shader t() { radiance = color(u); }
