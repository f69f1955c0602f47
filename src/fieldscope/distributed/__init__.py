"""Data-parallel rendering over MPI (issue 17): a k-d tree decomposition of the data, one box per rank
(:mod:`.decompose`), each rank drawing the part of every ray inside its box through the renderer's clip
range on the whole data's sample lattice, and an exact sort-last composite (:mod:`.composite`) of the
partial images on rank 0 (:mod:`.run`)."""
