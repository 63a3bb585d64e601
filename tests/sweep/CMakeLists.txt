erlvlm_add_test_suite(test_sweep SOURCES grid_test.cc local_test.cc LIBS erlvlm_sweep)
# The Slurm tests start a cluster each on this host: one at a time.
erlvlm_add_test_suite(test_sweep_slurm SOURCES slurm_test.cc LIBS erlvlm_sweep LOCK local_slurm)
# The idempotence and Slurm tests run the real program (and its training runs).
add_dependencies(test_sweep erlvlm)
add_dependencies(test_sweep_slurm erlvlm)
