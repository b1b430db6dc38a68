"""Shared library of the footstep planning framework: data model, messaging, plugins, parameters."""
from common.runtime.kernel_cache import arrange as _arrange_kernel_cache

_arrange_kernel_cache()  # before any kernel module: numba caches them by their sources' content
