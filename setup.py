"""The packaging that pyproject.toml cannot say: the three top-level folders install under one import
namespace, ``fsnet.shared``, ``fsnet.services`` and ``fsnet.tools``, so nothing named ``shared``, ``services`` or
``tools`` lands in a user's environment. Everything else is in pyproject.toml."""

from setuptools import find_packages, setup

FOLDERS = ("shared", "services", "tools")

setup(packages=[f"fsnet.{p}" for p in find_packages(include=[f"{f}*" for f in FOLDERS])],
      package_dir={f"fsnet.{f}": f for f in FOLDERS})
