#include "commands.h"
namespace erlvlm::cli {
void register_reward_commands(CLI::App&) {}
}
