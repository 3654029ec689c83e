"""Library functions behind each CLI command; every stage reads files and writes files."""
