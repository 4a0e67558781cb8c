// Figure 4 of the paper: per-beam colour from a 1D texture looked up by beamID, and a
// non-physical fall-off towards the eye.
//   fb(v) = exp((tex(beamID) - sigma_t) v)
//   fe(z) = sigma_t |sin(z)|
shader figure4(
    string ramp = "ramp" [[ string help = "1D colour ramp indexed by beam" ]],
    float eye_freq = 0.8 [[ string help = "frequency of the eye fall-off bands" ]],
)
{
    fb = exp((tex(ramp, hash(beamID)) - sigma_t) * v);
    fe = sigma_t * abs(sin(eye_freq * z)) * 4;
}
