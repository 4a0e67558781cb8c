"""Making beams: lights with Mitsuba 3's conventions and stratified emission, occluders
(meshes through Embree, analytic shapes), photon tracing with multiple scattering, and the
hard-edged spot generator."""
