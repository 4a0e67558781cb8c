// The generator kind's prelude: the defaults of its outputs, and seeded random numbers.
// A generator runs once per particle (and per chain vertex); everything here is a function
// of the particle's globals, so the same seed, frame and particle give the same beam.
#pragma once

vector gen_start()
{
    return P;
}

vector gen_dir()
{
    return N;
}

float gen_length()
{
    return 1.0;
}

// A file's widths are diameters (USD's convention).
float gen_radius()
{
    return width > 0.0 ? 0.5 * width : 0.05;
}

color gen_power()
{
    return Cd;
}

// Counter-based random numbers in [0, 1): stream k of this particle under the generator's
// seed.  rand is the same at every vertex of a chain (the chain moves as one); vrand
// differs per vertex.
float rand(int k)
{
    return hash(k, particle, seed);
}

float vrand(int k)
{
    return hash(k, particle, seed + 7919 * (vertex + 1));
}

// A unit vector perpendicular to the unit vector n.
vector perpendicular(vector n)
{
    vector a = abs(n[0]) < 0.9 ? vector(1, 0, 0) : vector(0, 1, 0);
    return normalize(cross(n, a));
}

// Uniform on the unit sphere, from streams k and k + 1.  sin from 1 - cos as (1 - c)(1 + c),
// never 1 - c * c: that loses every digit in float32 near the poles.
vector rand_sphere(int k)
{
    float t = rand(k);
    float c = 1.0 - 2.0 * t;
    float phi = TWO_PI * rand(k + 1);
    float r = 2.0 * sqrt(t * (1.0 - t));
    return vector(r * cos(phi), r * sin(phi), c);
}

// Uniform over the directions within half_angle (radians) of the unit vector axis, from
// streams k and k + 1.
vector rand_cone(vector axis, float half_angle, int k)
{
    float h = sin(0.5 * half_angle);
    float d = rand(k) * 2.0 * h * h;  // 1 - cos(theta), without cancellation
    float c = 1.0 - d;
    float phi = TWO_PI * rand(k + 1);
    float r = sqrt(max(0.0, d * (2.0 - d)));
    vector t = perpendicular(axis);
    vector b = cross(axis, t);
    return r * cos(phi) * t + r * sin(phi) * b + c * axis;
}
