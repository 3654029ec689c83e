"""The test suite; its folders mirror the packages of vslearn/ (packages, so basenames may repeat)."""
