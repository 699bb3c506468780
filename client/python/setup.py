"""Build hook: generates the relight.v1 stubs into relight_client/ before the package is built.

Everything else is in pyproject.toml. The proto is found at ../../proto (this directory inside the
relight repository) or at $RELIGHT_PROTO_DIR.
"""
import os
import sys

from setuptools import setup
from setuptools.command.build_py import build_py

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import generate_stubs  # noqa: E402  (beside this file)


class BuildWithStubs(build_py):
    def run(self):
        generate_stubs.generate()
        super().run()


setup(cmdclass={"build_py": BuildWithStubs})
