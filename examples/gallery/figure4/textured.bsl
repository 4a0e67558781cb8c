// Figure 4, second column: a per-beam colour from a 1D texture, in the attenuation along
// the beam and (as printed in the paper, of u) towards the eye.
//   fb(v) = exp((tex(beamID) - sigma_t) v)
//   fe(z) = exp((tex(beamID) - sigma_t) u)
shader figure4_textured(
    string ramp = "ramp" [[ string help = "1D colour ramp indexed by beam" ]],
)
{
    color t = tex(ramp, hash(beamID));
    fb = exp((t - sigma_t) * v);
    fe = exp((t - sigma_t) * u);
}
