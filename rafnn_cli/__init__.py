"""rafnn: reproduce, check and extend the RAFNN robot-control result of Vu et al."""

from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("rafnn")
except PackageNotFoundError:  # running from a checkout without an install
    __version__ = "0.1.0"

from rafnn_cli import _kernel_cache

_kernel_cache.configure(__version__)  # before any kernel module imports numba
