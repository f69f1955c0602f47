"""Compressed and neural fields: error-bounded codecs (SZ3, ZFP) for grids (:mod:`.codecs`), the file that
holds a compressed field (:mod:`.container`), ``fieldscope compress`` (:mod:`.compress`), how far a volume is
from its original (:mod:`.quality`) and the neural field's network (:mod:`.hashgrid`)
and its training (:mod:`.train`)."""
