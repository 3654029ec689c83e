"""Helpers shared by the tests that are not fixtures (no tests here): import as tests.helpers.X."""
