#include "erlvlm/core/gnuplot.h"

#include <fcntl.h>
#include <spawn.h>
#include <sys/wait.h>
#include <unistd.h>

#include <cstring>
#include <filesystem>
#include <fstream>

#include "erlvlm/core/error.h"

extern char** environ;

namespace erlvlm {
namespace fs = std::filesystem;

std::string gnuplot_text(const std::string& text) {
  std::string out = "'";
  for (char c : text) {
    if (c == '\'') out += "''";
    else if (static_cast<unsigned char>(c) < 0x20 || c == 0x7f) out += ' ';
    else out += c;
  }
  return out + "'";
}

void run_gnuplot(const std::string& dir_arg, const std::string& script) {
  // Absolute: the spawn changes directory before it opens the log.
  const std::string dir = fs::absolute(dir_arg).string();
  const std::string log = (fs::path(dir) / "gnuplot.log").string();
  posix_spawn_file_actions_t actions;
  posix_spawn_file_actions_init(&actions);
  // The child's working directory is set by the spawn itself: the parent's never changes.
  posix_spawn_file_actions_addchdir_np(&actions, dir.c_str());
  posix_spawn_file_actions_addopen(&actions, STDOUT_FILENO, log.c_str(), O_WRONLY | O_CREAT | O_TRUNC, 0644);
  posix_spawn_file_actions_adddup2(&actions, STDOUT_FILENO, STDERR_FILENO);
  posix_spawn_file_actions_addopen(&actions, STDIN_FILENO, "/dev/null", O_RDONLY, 0);
  std::string program = "gnuplot", argument = script;
  char* argv[] = {program.data(), argument.data(), nullptr};
  pid_t pid = 0;
  const int spawned = posix_spawnp(&pid, "gnuplot", &actions, nullptr, argv, environ);
  posix_spawn_file_actions_destroy(&actions);
  if (spawned != 0) {
    if (spawned == ENOENT) throw Error("gnuplot not found: install it (apt-get install gnuplot-nox)");
    throw Error("cannot run gnuplot in " + dir + ": " + std::strerror(spawned));
  }
  int status = 0;
  while (waitpid(pid, &status, 0) < 0 && errno == EINTR) {
  }
  if (WIFEXITED(status) && WEXITSTATUS(status) == 0) return;
  // gnuplot echoes the failing command, a caret line, then the message naming the script's line.
  std::ifstream in(log);
  std::string line, message;
  while (std::getline(in, line))
    if (line.find_first_not_of(" \t^") != std::string::npos) message = line;
  if (message.empty()) message = "exit " + std::to_string(WIFEXITED(status) ? WEXITSTATUS(status) : -1);
  throw Error("gnuplot failed on " + (fs::path(dir) / script).string() + ": " + message.substr(0, 200) +
              " (all of it in " + log + ")");
}

}  // namespace erlvlm
