"""Packaging that pyproject.toml cannot say: the repository's ``conf/`` ships inside the package.

``conf/`` stays where it is in the checkout; in a built wheel it is the package ``glamr._conf`` (package
data), which :func:`glamr.config.config_dir` finds when the package is installed (Hydra: ``pkg://glamr._conf``).
Everything else about the package is in pyproject.toml.
"""
from setuptools import find_packages, setup

setup(
    packages=[*find_packages("src"), "glamr._conf"],
    package_dir={"": "src", "glamr._conf": "conf"},
    package_data={"glamr": ["py.typed"], "glamr._conf": ["*.yaml", "**/*.yaml"]},
    include_package_data=False,
)
