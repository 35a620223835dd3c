"""The test suite; its folders mirror the packages (tests/dem, tests/database, ...).

Every folder, this one included, is a package, so that pytest imports each test module under its full name
(tests.database.test_database): two files may share a basename, and tests/database never stands in for the
database package on sys.path.
"""
