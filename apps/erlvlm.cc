// erlvlm: the command-line entry point. Thin: parses, dispatches, reports errors.
#include <cstdio>
#include <exception>
#include <string>

#include "commands.h"
#include "erlvlm/core/error.h"
#include "erlvlm/core/system.h"
#include "erlvlm/compute/cpu_memory.h"

namespace {

// What a bug report needs: the version, which of erlvlm's kernels this CPU runs (and the
// precisions open to it), and how the program was built.
std::string version_text() {
  const erlvlm::CpuLevel level = erlvlm::cpu_level();
  return std::string("erlvlm ") + ERLVLM_VERSION + "\ncpu: " + erlvlm::cpu_level_name(level) +
         " (reward inference fp32" + (level == erlvlm::CpuLevel::Avx512Bf16 ? " or bf16" : ", no bf16 at this level") +
         ")\nbuild: " + ERLVLM_BUILD_TYPE + ", GCC " + __VERSION__;
}

}  // namespace

int main(int argc, char** argv) {
  erlvlm::flush_subnormals_to_zero();
  erlvlm::keep_freed_memory_for_reuse();
  erlvlm::compute::cache_large_cpu_blocks();
  CLI::App app{"erlvlm: reinforcement learning from vision-language-model ratings (ERL-VLM)"};
  app.require_subcommand(1);
  app.set_version_flag("--version", version_text, "print the version, this CPU's kernel level and the build");
  erlvlm::cli::register_reward_commands(app);
  erlvlm::cli::register_env_commands(app);
  erlvlm::cli::register_teacher_commands(app);
  erlvlm::cli::register_train_commands(app);
  erlvlm::cli::register_offline_commands(app);
  erlvlm::cli::register_sweep_commands(app);
  try {
    erlvlm::cpu_level();  // an ERLVLM_CPU_LEVEL it does not know is an error before any work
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
