"""Helpers every spil package shares: argument checks (:mod:`.checks`), small SPD linear
algebra (:mod:`.linalg`) and the loader of the optional numba kernels (:mod:`.compiled`).
Private: their names may change between releases."""
