"""Command-line layer: parses arguments, calls the library, prints and writes."""
