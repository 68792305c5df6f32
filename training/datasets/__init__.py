"""Dataset readers and the synthetic sequence generator."""
