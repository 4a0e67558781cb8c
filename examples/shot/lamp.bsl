// A street lamp in fog over a tiled floor (examples/shot): the physically-based beams,
// with a slider for the fog's brightness on the live page (beamslc serve).
shader lamp(float fog = 1.0 [[ float min = 0, float max = 3, float step = 0.05,
                               string help = "brightness of the fog", interactive ]])
{
    ft *= fog;
}
