"""The four services of the framework; each runs as its own process (``python -m services.NAME``)."""
from common.runtime.kernel_cache import arrange as _arrange_kernel_cache

_arrange_kernel_cache()  # before any kernel module: numba caches them by their sources' content
