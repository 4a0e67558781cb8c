#include "b.bsl"
float fa(float x) { return x; }
