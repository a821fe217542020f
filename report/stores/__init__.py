"""Room ``stores``: the one reader of the stored data (run, flight, peers and machine
records of a result store; the paper's printed tables), below every other room."""
