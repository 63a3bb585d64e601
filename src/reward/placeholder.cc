// The reward module is being written.
