"""The paper's studies, the speed and RL benches and the demo pipeline: each a runnable module
(`python -m experiments.<study>`) over the installed `navplan` library. Not installed; nothing in the
library imports it."""
