"""Packaging beside pyproject.toml: the Hydra configs live in the top-level ``conf/`` of the repository and
ship inside the installed package as ``gpbal/conf`` (found by :func:`gpbal.cli.config_dir`)."""

import os

from setuptools import find_packages, setup

conf_groups = sorted(root.replace(os.sep, ".") for root, _, files in os.walk("conf")
                     if any(f.endswith(".yaml") for f in files))
setup(
    packages=find_packages(include=["gpbal", "gpbal.*"]) + ["gpbal." + g for g in conf_groups],
    package_dir={"gpbal.conf": "conf"},
    package_data={"gpbal." + g: ["*.yaml"] for g in conf_groups},
)
