"""navplan evaluation package."""
