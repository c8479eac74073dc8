"""The simulated person: what they write (characters), how they mean to write it (the
writing plan and its per-demonstration variation) and the hand that moves the leader."""
