"""Read pickles from datasets legnav did not write, without running their code.

A pickle names the callables that rebuild its objects, and `pickle.load` calls
whatever it names: a downloaded `traj_data.pkl` could run any command. This
Unpickler resolves only the few names that plain containers and numpy arrays
need; any other name is refused before it is imported, and the file is reported
as one error that names it.
"""

from __future__ import annotations

import io
import pickle
from pathlib import Path
from typing import Any

from ..errors import LogError

#: (module, name) pairs a dataset pickle may use: numpy array and scalar
#: reconstruction (numpy 1 and 2 spell the module differently), and a few builtins.
ALLOWED: frozenset[tuple[str, str]] = frozenset(
    {
        *(
            (mod, name)
            for mod in ("numpy.core.multiarray", "numpy._core.multiarray")
            for name in ("_reconstruct", "scalar")
        ),
        ("numpy", "ndarray"),
        ("numpy", "dtype"),
        ("numpy.core.numeric", "_frombuffer"),
        ("numpy._core.numeric", "_frombuffer"),
        ("_codecs", "encode"),  # numpy arrays pickled with protocol 2 carry their bytes through it
        ("collections", "OrderedDict"),
        *(("builtins", n) for n in ("set", "frozenset", "complex", "bytearray", "slice", "range")),
    }
)


class RestrictedUnpickler(pickle.Unpickler):
    """An Unpickler that resolves only the names in `ALLOWED`."""

    def find_class(self, module: str, name: str) -> Any:
        if (module, name) not in ALLOWED:
            raise pickle.UnpicklingError(
                f"refusing to load {module}.{name} (only containers and numpy arrays are allowed)"
            )
        return super().find_class(module, name)


def load(path: str | Path) -> Any:
    """The object in the pickle file `path`; LogError naming the file if it cannot be read safely."""
    path = Path(path)
    try:
        data = path.read_bytes()
    except OSError as e:
        raise LogError(path, f"cannot read: {e.strerror or e}") from None
    try:
        return RestrictedUnpickler(io.BytesIO(data)).load()
    except pickle.UnpicklingError as e:
        raise LogError(path, f"not a pickle legnav can read safely: {e}") from None
    except Exception as e:  # a corrupt pickle raises almost anything (EOFError, ValueError, ...)
        raise LogError(path, f"not a readable pickle: {type(e).__name__}: {e}") from None
