"""pcnl-rig: rig controller, data logger and simulated devices for robotic needle insertion.

A UR5 arm pushes a percutaneous needle into ballistic gel at constant velocity while a Robotiq FT300 at the wrist
measures the forces; a lumped-parameter needle–tissue model predicts them.
"""

from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("pcnl-rig")
except PackageNotFoundError:  # running from a source tree that was not installed
    __version__ = "0.0.0+unknown"

__all__ = ["__version__"]
