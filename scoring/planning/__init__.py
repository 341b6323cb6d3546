"""Reference planners that live beside the scorer (PDM-Closed, EP's normaliser)."""
