"""The content-addressed cache: ``<cache>/<stage>/<key>/`` entries of atomically committed parts."""

from jdof_pipe.cache.entry import Entry
from jdof_pipe.cache.keys import cache_key

__all__ = ["Entry", "cache_key"]
