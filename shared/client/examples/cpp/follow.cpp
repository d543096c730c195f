// follow: a robot framework's view of refsense, in C++ against refsense_client.h.
//
// Waits on the client's descriptor (and stdin) in one poll(2) loop, as a framework's own event
// loop would; prints every whistle, gesture and decision as a JSON line with its latency since
// capture; publishes the robot's pose 10 times a second. stdin takes commands:
//   pose X Y THETA CONFIDENCE [HEAD_YAW]   the pose to publish from now on (metres, radians)
//   quit                                    close and exit (so does the end of stdin)
//
// Build (see shared/client/README.md):
//   g++ -std=c++17 -O2 -I shared/client/include shared/client/examples/cpp/follow.cpp
//       -L target/debug -lrefsense_client -Wl,-rpath,$PWD/target/debug -o follow
#include <poll.h>
#include <unistd.h>
#include <fcntl.h>

#include <chrono>
#include <cstdio>
#include <cstring>
#include <sstream>
#include <string>

#include "refsense_client.h"

namespace {

double ms(uint64_t ns) { return static_cast<double>(ns) / 1e6; }

void on_decision(const RefsenseDecision* d, void*) {
  std::printf(
      "{\"event\":\"decision\",\"state\":\"%s\",\"gc_state\":\"%s\",\"source\":\"%s\","
      "\"set_play\":%u,\"kicking_team\":%u,\"stopped\":%u,\"confidence\":%.3f,"
      "\"since_ns\":%llu,\"latency_ms\":%.3f,\"transport_ms\":%.3f}\n",
      refsense_state_name(d->state), refsense_state_name(d->gc_state),
      refsense_source_name(d->source), d->set_play, d->kicking_team, d->stopped,
      d->confidence, static_cast<unsigned long long>(d->since_ns), ms(d->stamp.latency_ns),
      ms(d->stamp.received_ns - d->stamp.published_ns));
  std::fflush(stdout);
}

void on_whistle(const RefsenseWhistle* w, void*) {
  std::printf(
      "{\"event\":\"whistle\",\"kind\":\"%s\",\"confidence\":%.3f,\"peak_hz\":%.0f,"
      "\"channels_voted\":%u,\"latency_ms\":%.3f}\n",
      w->kind == REFSENSE_WHISTLE_ONSET ? "onset" : "whole", w->confidence,
      w->peak_frequency_hz, w->channels_voted, ms(w->stamp.latency_ns));
  std::fflush(stdout);
}

void on_gesture(const RefsenseGesture* g, void*) {
  std::printf(
      "{\"event\":\"gesture\",\"gesture\":\"%s\",\"frames\":%u,\"probability\":%.3f,"
      "\"latency_ms\":%.3f}\n",
      refsense_gesture_name(g->gesture), g->frames, g->probability, ms(g->stamp.latency_ns));
  std::fflush(stdout);
}

// One stdin command; false on "quit".
bool command(const std::string& line, RefsensePose& pose) {
  std::istringstream in(line);
  std::string word;
  in >> word;
  if (word == "quit") return false;
  if (word == "pose") {
    RefsensePose p = pose;
    p.head_yaw_rad = 0.0f;
    if (in >> p.x_m >> p.y_m >> p.theta_rad >> p.confidence) {
      in >> p.head_yaw_rad;
      pose = p;
      std::printf("{\"event\":\"pose\",\"x_m\":%.2f,\"y_m\":%.2f,\"theta_rad\":%.3f}\n",
                  pose.x_m, pose.y_m, pose.theta_rad);
    } else {
      std::fprintf(stderr, "follow: expected `pose X Y THETA CONFIDENCE [HEAD_YAW]`, got `%s`\n",
                   line.c_str());
    }
  } else if (!word.empty()) {
    std::fprintf(stderr, "follow: unknown command `%s` (pose, quit)\n", word.c_str());
  }
  std::fflush(stdout);
  return true;
}

}  // namespace

int main() {
  if (refsense_client_abi_version() != REFSENSE_CLIENT_ABI_VERSION) {
    std::fprintf(stderr, "follow: librefsense_client has ABI %u, this header %u: rebuild\n",
                 refsense_client_abi_version(), REFSENSE_CLIENT_ABI_VERSION);
    return 2;
  }
  RefsenseClient* client = refsense_client_open("follow-cpp");
  if (client == nullptr) {
    std::fprintf(stderr, "follow: %s\n", refsense_client_last_error());
    return 1;
  }
  RefsenseDecision latest;
  if (refsense_client_latest_decision(client, &latest) == REFSENSE_OK_VALUE) {
    on_decision(&latest, nullptr);
  }
  std::printf("{\"event\":\"ready\",\"abi\":%u}\n", refsense_client_abi_version());
  std::fflush(stdout);

  RefsensePose pose{};
  pose.confidence = 0.0f;  // nothing known until the first `pose` command
  pose.ball_age_s = -1.0f;
  const RefsenseCallbacks callbacks{on_decision, on_whistle, on_gesture, nullptr};
  fcntl(STDIN_FILENO, F_SETFL, fcntl(STDIN_FILENO, F_GETFL) | O_NONBLOCK);
  std::string pending;
  bool running = true;
  auto last_pose = std::chrono::steady_clock::now() - std::chrono::seconds(1);
  while (running) {
    pollfd fds[2] = {{refsense_client_fd(client), POLLIN, 0}, {STDIN_FILENO, POLLIN, 0}};
    if (poll(fds, 2, 100) < 0) continue;  // a signal: go round
    if (refsense_client_dispatch(client, &callbacks) < 0) {
      std::fprintf(stderr, "follow: %s\n", refsense_client_last_error());
    }
    if (fds[1].revents & (POLLIN | POLLHUP)) {
      char buf[256];
      ssize_t n = read(STDIN_FILENO, buf, sizeof buf);
      if (n == 0) running = false;
      for (ssize_t i = 0; i < n; ++i) {
        if (buf[i] != '\n') {
          pending.push_back(buf[i]);
          continue;
        }
        running = running && command(pending, pose);
        pending.clear();
      }
    }
    const auto now = std::chrono::steady_clock::now();
    if (pose.confidence > 0.0f && now - last_pose >= std::chrono::milliseconds(100)) {
      last_pose = now;
      if (refsense_client_publish_pose(client, &pose) != 0) {
        std::fprintf(stderr, "follow: %s\n", refsense_client_last_error());
      }
    }
  }
  RefsenseClientStats stats{};
  refsense_client_stats(client, &stats);
  std::printf(
      "{\"event\":\"stats\",\"decisions\":%llu,\"whistles\":%llu,\"gestures\":%llu,"
      "\"poses_published\":%llu,\"lost\":%llu}\n",
      static_cast<unsigned long long>(stats.decisions),
      static_cast<unsigned long long>(stats.whistles),
      static_cast<unsigned long long>(stats.gestures),
      static_cast<unsigned long long>(stats.poses_published),
      static_cast<unsigned long long>(stats.lost));
  refsense_client_close(client);
  return 0;
}
