// Figure 4, fifth column: per-beam colour along the beam and a sharpened view dependence.
//   fb(v) = exp((tex(beamID) - sigma_t) v)
//   ff(theta) = (rho(theta) / sin(theta))^2
shader figure4_squared(
    string ramp = "ramp" [[ string help = "1D colour ramp indexed by beam" ]],
)
{
    fb = exp((tex(ramp, hash(beamID)) - sigma_t) * v);
    ff = (phase(cos_theta) * inv_sin_theta)^2;
}
