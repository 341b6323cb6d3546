"""What every navplan package leans on and nothing in it knows about driving: fingerprints of what
made an output, atomic writes, output locks, worker processes, `package.module:Name` specs, feature files."""
