"""navplan policies package."""
