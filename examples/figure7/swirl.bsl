// Figure 7 of the paper: procedural beams that light the surfaces around them.  Each
// particle is a chain spiralling up around the teapot; the render adds the light these
// beams scatter onto the teapot and the floor (point-based, docs/pbgi.md).
generator swirl(
    float turns = 1.3 [[ string help = "turns of each spiral" ]],
    float reach = 1.9 [[ string help = "radius at the top" ]],
    attribute float hue = 0.5,
)
{
    float t = vertex / (vertices - 1.0);
    float a = TWO_PI * (rand(0) + turns * t) + 0.4 * time;
    float r = 1.25 + (reach - 1.25) * t + 0.1 * snoise(vector(rand(1) * 20, t * 3, 0));
    start = vector(r * cos(a), 0.15 + 1.6 * t + 0.15 * rand(2), r * sin(a));
    radius = 0.03 + 0.05 * t;
    power = mix(color(1.0, 0.65, 0.3), color(0.4, 0.6, 1.0), rand(3)) * 1.2 * (1 - 0.6 * t);
    hue = rand(3);
}
