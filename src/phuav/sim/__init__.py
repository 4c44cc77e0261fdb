"""The simulator: declared layouts, the compiled loop and kernel, results."""
