"""Tests that Foxglove's own TypeScript readers (run with node) read the logs we write."""
