"""IO adapters at the edges: files in, arrays out (and back)."""
