"""The thesis's chapter-4 experiments, generated from a seed: `balls` (section 4.3),
`hanoi` (section 4.4) and `pruning` (section 4.6). Each returns its table's rows;
`stare experiment NAME` prints them and draws the plot."""
