"""From a checked program to an OpenCL kernel: analyses, optimiser passes, code generation,
the kernel's source, and the compile pipeline (``beamsl.compile`` -> ``Shader``)."""
