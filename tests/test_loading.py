"""Loading cached compiled code waits less (issue 31 item 4): numba's cache loads without its registries' refresh."""

from __future__ import annotations

from numba.core import caching

from ionocraft.simulation import jit


def test_the_cache_loads_without_refreshing_the_target_context():
    assert jit._load_cached_without_refresh() is True            # in place since the kernel's import, once
    assert getattr(caching.Cache.load_overload, "_without_refresh", False)
    assert jit._load_cached_without_refresh() is True
