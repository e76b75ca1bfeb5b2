"""The floor both models stand on: it imports nothing of the project above it, and knows
nothing of the reports or of where the project keeps its files.

`scene`        the one parameter schema (frozen dataclasses, validation, TOML in and out)
`field_rules`  a field's rule and the check of one value
`fields`       what each scene field means (unit, where it enters)
`keys`         the one key of a particle realization and the names built on it
`names`        the Dataset vocabulary of both models' results
`errors`       the project's typed errors
`io`           atomic result files
`memory`       whether a run fits this machine's memory
`jit`          Numba flags
`threads`      one thread per process
`options`      the shared command-line options
`progress`     progress of long runs: a bar on a terminal, plain lines elsewhere
"""
