"""Builds the optional fused CPU soft-DTW kernel; everything else is declared in pyproject.toml.

The kernel is optional: where it cannot be compiled, vecsim.softdtw.metric runs the same recursion as
torch tensor operations (slower on the CPU, and the path used on CUDA).
"""

from setuptools import Extension, setup

# -march=native: the kernel is built where it runs (make installs from source on each machine).
flags = ["-O3", "-march=native", "-mprefer-vector-width=512", "-ffast-math", "-fopenmp-simd", "-std=c99"]

setup(
    ext_modules=[
        Extension(
            "vecsim.softdtw._kernel",
            sources=["vecsim/softdtw/_kernel.c"],
            depends=["vecsim/softdtw/_kernel.h"],
            extra_compile_args=flags,
            libraries=["m", "pthread"],
            optional=True,
        )
    ]
)
