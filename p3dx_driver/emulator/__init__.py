"""The protocol-level emulator: an ARCOS robot and its scanners, speaking their real bytes.

Importing the package registers its scanners for ``lockstep://`` laser specs
(:mod:`p3dx_driver.emulator.lasers`)."""

from p3dx_driver.emulator import lasers as lasers  # noqa: F401  (registers the lockstep:// scanners)
