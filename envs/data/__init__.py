"""Scene sources: plain JSON, the procedural generator, and (with their data) real logs."""
