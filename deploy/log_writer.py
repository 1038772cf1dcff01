"""``python -m deploy.log_writer PATH NCOLS``: the runtime's CSV writer, in its own process.

The runtime's loop fills preallocated float64 blocks (:class:`deploy.runtime.CsvLog`); a thread of the runtime's
process hands each full block to this process through a pipe (``os.write`` releases the GIL: the loop never waits
for it), and this process formats the rows. Formatting in a thread of the runtime's process held the GIL for tens of
milliseconds per block and raised the cycle period's p99 from ~0.01 ms to ~0.5 ms (``python -m simrobot.bench``).

Reads raw little-endian float64 rows of ``NCOLS`` values from stdin until EOF and appends them to ``PATH`` (whose
header the runtime wrote): the first column (time, s) with 6 decimals, the others with 6 significant digits.
"""

from __future__ import annotations

import sys

import numpy as np


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    path, ncols = argv[0], int(argv[1])
    row_bytes = 8 * ncols
    fmt = ["%.6f"] + ["%.6g"] * (ncols - 1)
    src = sys.stdin.buffer
    rest = b""
    with open(path, "a", buffering=1 << 20) as f:
        while True:
            chunk = src.read(1 << 20)
            if not chunk:
                break
            data = rest + chunk
            n = len(data) // row_bytes
            rest = data[n * row_bytes:]
            if n:
                rows = np.frombuffer(data[: n * row_bytes], dtype="<f8").reshape(n, ncols)
                np.savetxt(f, rows, delimiter=",", fmt=fmt)
    return 0


if __name__ == "__main__":
    sys.exit(main())
