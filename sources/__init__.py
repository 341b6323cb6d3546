"""Scenes by name or path (`catalog.open_source`) and what keeps scenes with their scoring caches: the
scene store and the highway scenes with their PDM-Closed plans. It sits above `navplan.data` and
`navplan.scoring` because those caches carry the scorer's version."""
