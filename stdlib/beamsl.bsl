// Convenience header for user shaders: everything in the stdlib.
#pragma once
#include "physical.bsl"
