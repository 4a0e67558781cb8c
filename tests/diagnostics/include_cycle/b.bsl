#include "a.bsl"
float fb(float x) { return x; }
