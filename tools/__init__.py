"""The beliefbot command and its subcommands, and the benchmarks."""
