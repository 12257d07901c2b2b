"""Floor 2: files — atomic writes and the manifest (:mod:`.atomic`), run files (:mod:`.runfile`), checkpoints
(:mod:`.checkpoint`), viewer files (:mod:`.viewers`) and the result of a run (:mod:`.results`).

The names below were the module ``warp_sph.io`` before 0.2 and stay importable from here."""

from .atomic import (atomic_h5, atomic_path, check_writable, companion_paths, environment, jsonable, manifest,
                     partial_path, pvd_path, remove_orphans, study_manifest, write_text_atomic, xdmf_path)
from .checkpoint import read_checkpoint, write_checkpoint
from .h5md import read_h5md, write_h5md
from .results import RunResult
from .runfile import RunWriter, info, output_dtype, read_result, run_file_id, write_result
from .viewers import write_vtu, write_xdmf

__all__ = ["RunResult", "RunWriter", "atomic_h5", "atomic_path", "check_writable", "companion_paths", "environment",
           "info", "jsonable", "manifest", "output_dtype", "partial_path", "pvd_path", "read_checkpoint",
           "read_result", "remove_orphans", "run_file_id", "study_manifest", "write_checkpoint", "write_result",
           "write_text_atomic", "write_vtu", "write_xdmf", "xdmf_path", "read_h5md", "write_h5md"]
