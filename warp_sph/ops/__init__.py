"""Floor 3: the discrete operators — the two plugin contracts and their registries (:mod:`.spec`), the pair
context and operator passes (:mod:`.context`, :mod:`.passes`), Laplacian weights, moments and passes, the row-sum
and first-moment solves (:mod:`.rowsum`), operator adjoints and evaluation (:mod:`.evaluate`)."""
