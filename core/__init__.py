"""Project-wide helpers every package uses: the bad-input error and its exit code
(``core.errors``) and atomic file output (``core.atomic_io``). Plain Python, no pydrake."""
