"""The test suite (a package, so test modules share tests.conftest and tests.reference)."""
