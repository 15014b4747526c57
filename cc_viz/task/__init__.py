"""Task files: the schema, loading and validation, the generator, uploads."""
