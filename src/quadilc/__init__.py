"""quadilc: quadrotor trajectory tracking with MPC feedback and iterative learning control."""

from quadilc._kernel_cache import configure as _configure_kernel_cache

__version__ = "0.1.0"

#: Where this source tree's compiled kernels are cached (see :mod:`quadilc._kernel_cache`).
KERNEL_CACHE = _configure_kernel_cache()
