// Runs the project's driver binaries from tests, as a user would from a shell: one helper for a
// run to completion and one for a run interrupted by a signal at a known point.
#pragma once

#include <chrono>
#include <csignal>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <string>
#include <sys/wait.h>
#include <thread>
#include <unistd.h>

namespace dem_test {

namespace fs = std::filesystem;

struct Run {
  int code; // the exit status, or 128 + signal when the process died of one (as a shell reports)
  std::string log;
};

// The soft glass of the paper's Table 1 (E = 1e7 Pa, e = 0.8, mu_p = 0.5) as a collide material,
// named `name`, with restitution e.
inline std::string glass_material_toml(const std::string& name, double e) {
  return "[[material]]\nname = \"" + name +
         "\"\nyoungs_modulus = 1e7\npoisson_ratio = 0.3\ndensity = 2650\nrestitution = " +
         std::to_string(e) + "\nfriction = 0.5\n";
}
inline const std::string glass_material = glass_material_toml("glass", 0.8);

inline std::string read_text(const fs::path& file) {
  std::stringstream s;
  s << std::ifstream(file).rdbuf();
  return s.str();
}

// Field K (0-based) of one CSV row, as a number.
inline double csv_field(const std::string& row, int k) {
  std::stringstream s(row);
  std::string f;
  for (int i = 0; i <= k; ++i)
    std::getline(s, f, ',');
  return std::stod(f);
}

// The shell command that runs drivers/BINARY with ARGS, stdout and stderr into LOG.
inline std::string driver_command(const std::string& binary, const std::string& args,
                                  const fs::path& log) {
  return std::string(std::getenv("DEM_BUILD")) + "/drivers/" + binary + " " + args + " > " +
         log.string() + " 2>&1";
}

inline int exit_code(int status) {
  return WIFSIGNALED(status) ? 128 + WTERMSIG(status) : WEXITSTATUS(status);
}

inline Run run_driver(const std::string& binary, const std::string& args, const fs::path& log) {
  const int status = std::system(driver_command(binary, args, log).c_str());
  return {exit_code(status), read_text(log)};
}

// Starts the driver, waits until its log contains MARKER, then sends SIGNAL. The point of
// interruption is thereby a phase of the run, not a wall-clock time that a faster machine
// outruns. The driver must flush its log lines (it line-buffers stdout).
inline Run interrupt_driver(const std::string& binary, const std::string& args, const fs::path& log,
                            const std::string& marker, int signal = SIGTERM) {
  fs::remove(log);
  const std::string cmd = "exec " + driver_command(binary, args, log);
  const pid_t pid = fork();
  if (pid == 0) {
    execl("/bin/sh", "sh", "-c", cmd.c_str(), static_cast<char*>(nullptr));
    _exit(127);
  }
  int status = 0;
  for (;;) {
    if (waitpid(pid, &status, WNOHANG) == pid) return {exit_code(status), read_text(log)};
    if (read_text(log).find(marker) != std::string::npos) break;
    std::this_thread::sleep_for(std::chrono::milliseconds(2));
  }
  kill(pid, signal);
  waitpid(pid, &status, 0);
  return {exit_code(status), read_text(log)};
}

} // namespace dem_test
