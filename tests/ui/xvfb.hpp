// A private X server for GL tests: starts Xvfb on a display it picks itself
// (-displayfd), sets DISPLAY, and kills it at the end. `reason` says why it
// could not start (the test then skips).
#pragma once

#include <fcntl.h>
#include <poll.h>
#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <cstdlib>
#include <string>

namespace digiteyes::test {

class Xvfb {
 public:
  Xvfb() {
    if (std::system("command -v Xvfb > /dev/null 2>&1") != 0) {
      reason_ = "Xvfb is not installed (scripts/packages-test.txt: xvfb)";
      return;
    }
    int fds[2];
    if (pipe(fds) != 0) {
      reason_ = "no pipe";
      return;
    }
    pid_ = fork();
    if (pid_ == 0) {
      dup2(fds[1], 3);
      int devnull = open("/dev/null", O_WRONLY);
      if (devnull >= 0) {
        dup2(devnull, 1);
        dup2(devnull, 2);
      }
      setpgid(0, 0);
      execlp("Xvfb", "Xvfb", "-displayfd", "3", "-screen", "0", "1024x768x24", "-nolisten", "tcp",
             "-noreset", static_cast<char*>(nullptr));
      _exit(127);
    }
    close(fds[1]);
    std::string num;
    pollfd p{fds[0], POLLIN, 0};
    while (poll(&p, 1, 10000) > 0) {
      char c;
      if (read(fds[0], &c, 1) != 1) break;
      if (c == '\n') break;
      num += c;
    }
    close(fds[0]);
    if (num.empty()) {
      reason_ = "Xvfb did not start";
      stop();
      return;
    }
    display_ = ":" + num;
    setenv("DISPLAY", display_.c_str(), 1);
  }
  ~Xvfb() { stop(); }
  Xvfb(const Xvfb&) = delete;
  Xvfb& operator=(const Xvfb&) = delete;

  bool ok() const { return !display_.empty(); }
  const std::string& reason() const { return reason_; }
  const std::string& display() const { return display_; }

 private:
  void stop() {
    if (pid_ > 0) {
      kill(pid_, SIGTERM);
      int st = 0;
      waitpid(pid_, &st, 0);
      pid_ = -1;
    }
  }
  pid_t pid_ = -1;
  std::string display_, reason_;
};

}  // namespace digiteyes::test
