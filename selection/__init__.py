"""navplan selection package."""
