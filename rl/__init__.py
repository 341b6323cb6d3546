"""navplan rl package."""
