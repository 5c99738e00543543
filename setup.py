"""The package layout: ``jaxglove*`` from the source tree, and the shipped configs as package data.

The configs stay in the repository's top-level ``configs/`` and install as ``jaxglove/configs`` (the
rest of the metadata is in ``pyproject.toml``).
"""

from setuptools import find_packages, setup

setup(
    packages=[*find_packages(include=["jaxglove", "jaxglove.*"]), "jaxglove.configs", "jaxglove.configs.sweeps"],
    package_dir={"jaxglove.configs": "configs"},
    package_data={"jaxglove": ["plant/assets/*.xml"], "jaxglove.configs": ["*.toml", "sweeps/*.toml"]},
)
