"""Floor 2: neighbour search — the loop context and cell grid (:mod:`.grid`), the neighbour list (:mod:`.nlist`),
the cell order (:mod:`.order`) and the one neighbour-loop builder (:mod:`.gather`).

The names below were the module ``warp_sph.neighbours`` before 0.2 and stay importable from here."""

from .cells import CellGrid
from .grid import (SEARCHES, cell_funcs, free_memory, neighbour_context, neighbour_test_func, particle_index_func,
                   separation_func, shifted_context, with_offset)
from .hashgrid import HashGridCells
from .nlist import ListDoesNotFit, NeighbourGrid
from .order import CellOrder

__all__ = ["SEARCHES", "CellGrid", "HashGridCells", "CellOrder", "ListDoesNotFit", "NeighbourGrid", "cell_funcs",
           "free_memory", "neighbour_context", "neighbour_test_func", "particle_index_func", "separation_func",
           "shifted_context", "with_offset"]
