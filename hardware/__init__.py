"""What runs on, or speaks for, a drifter (ROADMAP item 1): policy-file reader, on-board
hybrid-automaton controller (SPEC §6), drifter agent, simulator and shore gateway."""
