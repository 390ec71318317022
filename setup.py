"""The one C extension, ``links.negotiation._wire`` (the rest of the build is pyproject.toml).

``-ffp-contract=off``: the extension must round as the Python it replaced does (no fused
multiply-add), so a closed loop over a modem is the same to the bit.
"""

from setuptools import Extension, setup

setup(ext_modules=[Extension("links.negotiation._wire", ["links/negotiation/_wire.c"],
                             extra_compile_args=["-O2", "-ffp-contract=off"])])
