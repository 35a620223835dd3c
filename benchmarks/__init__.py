"""Side-by-side studies of the engine, the store and designkit, and their comparison with peer engines.

Each module is a script (``python benchmarks/NAME.py --help``) and, for the tests of its analysis, a module of
this package (``from benchmarks import fidelity_study``). The library (dem, database, designkit) never imports
it.
"""
