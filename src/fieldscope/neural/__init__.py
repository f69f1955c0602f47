"""Compressed and neural fields: error-bounded codecs (SZ3, ZFP) for grids (:mod:`.codecs`), the file that
holds a compressed field (:mod:`.container`) and ``fieldscope compress`` (:mod:`.compress`)."""
