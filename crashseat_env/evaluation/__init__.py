"""Playing controllers: the one policy interface, the one episode runner, the evaluation grid and the
named scoring suites."""
