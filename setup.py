"""The C extensions (the rest of the build is pyproject.toml).

- ``links.negotiation._wire``: the negotiation codec's packing, interpolation and frames;
- ``controllers.backends.newton_kkt._loop``: the Riccati path's Newton iterations and sensitivity step;
- ``cosim.fmi._stepping``: the FMI master's steps of FMI 2.0 instances.

``-ffp-contract=off``: each must round as the Python it replaced does (no fused multiply-add), so a
closed loop is the same to the bit.
"""

from setuptools import Extension, setup

COMPILE_ARGS = ["-O2", "-ffp-contract=off"]

setup(ext_modules=[
    Extension("links.negotiation._wire", ["links/negotiation/_wire.c"], extra_compile_args=COMPILE_ARGS),
    Extension("controllers.backends.newton_kkt._loop", ["controllers/backends/newton_kkt/_loop.c"],
              extra_compile_args=COMPILE_ARGS),
    Extension("cosim.fmi._stepping", ["cosim/fmi/_stepping.c"], extra_compile_args=COMPILE_ARGS),
])
