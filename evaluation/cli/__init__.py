"""The `navplan` command line: the table of commands (`main`), their shared arguments and error
handling (`commands`), and the commands that live nowhere else."""
