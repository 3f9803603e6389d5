"""The compiled engine: the whole simulation step in Numba, one biped per loop body.

The NumPy stages of `simkit` (kinematics, control, actuation, contact, forces, passive,
dynamics, integrator, muscles, reflexes) are the readable reference of every formula; each has
its kernel beside it (`simkit/*_kernel.py`, `simkit/control/kernel.py`,
`simkit/muscle/kernel.py`), and this package orders them (`step`), dispatches the optional
ones (`stages`), runs a batch (`engine`) and caches the machine code (`cache`): the same step
with per-biped loops compiled by Numba, many steps per call, so Python runs once per
observation instead of a few hundred times per step. Importing it compiles nothing: the
kernels compile on first use (or load from the on-disk cache, see `simkit.compiled.cache`).

Conventions of every kernel module:

* Tables: a Python builder turns the NumPy engine's static records (Model, ControlSpec,
  MuscleModel, ...) into a module-level `collections.namedtuple` of C-contiguous float64 /
  int64 / bool arrays and Python scalars (float, int, bool): the compiled model. Tables are
  built once per model (or per batch of parameters) and never changed.
* One biped at a time: a stage function is `@kernel` (njit, cached), takes the tables, that
  biped's inputs (1-biped views such as q[b]) and writes its outputs into arrays it is handed.
  It allocates nothing: its scratch arrays come in a per-biped work namedtuple made once per
  engine (the `make_*_work` builders). Per-biped parameters come as the batch's namedtuple and
  the row b. So a biped's result cannot depend on its batch, and one biped is one loop body:
  the shape of a GPU kernel with one thread per biped.
* Arithmetic: plain loops over small fixed dimensions (3, 4, 6); no BLAS, no fast-math, no
  parallel reductions, so the bits do not depend on the CPU's BLAS kernel. Agreement with the
  NumPy stages is to rounding (<= 1e-12 relative), not bit for bit: sums run in another order.
"""
from simkit.compiled.cache import kernel

__all__ = ["kernel"]
