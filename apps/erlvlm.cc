// erlvlm: the command-line entry point. Thin: parses, dispatches, reports errors.
#include <cstdio>
#include <exception>

#include "commands.h"
#include "erlvlm/core/error.h"
#include "erlvlm/core/system.h"
#include "erlvlm/reward/cpu_memory.h"

int main(int argc, char** argv) {
  erlvlm::flush_subnormals_to_zero();
  erlvlm::keep_freed_memory_for_reuse();
  erlvlm::reward::cache_large_cpu_blocks();
  CLI::App app{"erlvlm: reinforcement learning from vision-language-model ratings (ERL-VLM)"};
  app.require_subcommand(1);
  erlvlm::cli::register_reward_commands(app);
  erlvlm::cli::register_env_commands(app);
  erlvlm::cli::register_teacher_commands(app);
  erlvlm::cli::register_train_commands(app);
  try {
    app.parse(argc, argv);
  } catch (const CLI::ParseError& e) {
    return app.exit(e);
  } catch (const erlvlm::Error& e) {
    std::fprintf(stderr, "erlvlm: error: %s\n", e.what());
    return 2;
  } catch (const std::exception& e) {
    std::fprintf(stderr, "erlvlm: internal error: %s\n", e.what());
    return 3;
  }
  return 0;
}
