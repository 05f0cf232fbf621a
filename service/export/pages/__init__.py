"""The pages a person reads or prints: the datasheet and its figures, the comparison and a
tower's history, the shared page and its PDF print in Chromium."""
