#include "stop_signals.h"

#include <signal.h>

#include <atomic>
#include <cstdio>
#include <cstdlib>

namespace erlvlm::cli {
namespace {
std::atomic<int> received{0};
extern "C" void remember_signal(int sig) { received.store(sig); }
}  // namespace

std::function<bool()> stop_on_signals() {
  struct sigaction action {};
  action.sa_handler = remember_signal;
  sigemptyset(&action.sa_mask);
  sigaction(SIGTERM, &action, nullptr);
  sigaction(SIGUSR1, &action, nullptr);
  return [] { return received.load() != 0; };
}

void exit_if_stopped_by_signal(const train::TrainResult& result, const std::string& run_dir) {
  const int sig = received.load();
  if (!result.stopped || sig == 0) return;
  std::fflush(stdout);
  std::fprintf(stderr, "stopped at step %lld on signal %d, checkpoint saved: erlvlm ... --resume %s goes on\n",
               static_cast<long long>(result.steps), sig, run_dir.c_str());
  std::exit(128 + sig);
}

}  // namespace erlvlm::cli
