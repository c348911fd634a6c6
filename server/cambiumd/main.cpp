// cambiumd: the Cambium HTTP batch service (docs/http.md).
//   cambiumd [--listen HOST:PORT] [--cache-dir DIR] ...   (cambiumd --help lists every flag)
// Prints "cambiumd: listening on http://HOST:PORT" on stdout once the socket is bound and
// the service is open (port 0 picks a free one). SIGTERM or SIGINT: graceful shutdown
// (readiness off, listener closed, requests in progress finished, exit 0); a second
// signal exits at once. Exit codes: 0 after a signal, 1 start-up failure (cache folder,
// bind, OpenCL), 2 bad flags.
//
// Process model (docs/operations.md): by default this process is a supervisor. It binds
// the listening socket, then forks the serving process, which inherits the socket (during
// a restart connections wait in the backlog instead of being refused), and restarts it
// when it crashes (a signal), when its watchdog ends it (status 70: a compute stuck past
// its time budget + --watchdog-grace) or when it stops heartbeating for
// --heartbeat-timeout (then the supervisor SIGKILLs it), with a backoff of 0.1 s doubling
// to 5 s (reset after 30 s of service). SIGTERM/SIGINT are forwarded to the serving
// process; its exit status (0 or 1) becomes the supervisor's. The serving process is
// this program exec'ed afresh (fork + exec, nothing but the two descriptors inherited) and
// dies with the supervisor (PR_SET_PDEATHSIG), so a SIGKILL of the supervisor leaves no
// orphan holding the port. --no-supervise runs one process that serves (for debugging).
#include <fcntl.h>
#include <netdb.h>
#include <netinet/in.h>
#include <netinet/tcp.h>
#include <poll.h>
#include <pthread.h>
#include <signal.h>
#include <sys/prctl.h>
#include <sys/signalfd.h>
#include <sys/socket.h>
#include <sys/wait.h>
#include <unistd.h>

#include <atomic>
#include <cerrno>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <memory>
#include <string>
#include <thread>
#include <vector>

#include "core/process_tuning.hpp"
#include "http/options.hpp"
#include "http/service.hpp"
#include "http/watchdog.hpp"

extern char** environ;

namespace {

using Clock = std::chrono::steady_clock;

// Set by the supervisor for the serving process it starts: "LISTEN_FD:HEARTBEAT_FD:
// CRASH:WATCHDOG:HEARTBEAT:EXIT" (the restart counts so far). Internal, not a flag.
constexpr char kServingVar[] = "CAMBIUM_SERVING_PROCESS";

std::string shown_host(const cambium::http::ServiceOptions& opt) {
    return opt.host.find(':') != std::string::npos ? "[" + opt.host + "]" : opt.host;
}

void print_listening(const cambium::http::ServiceOptions& opt, int port) {
    std::printf("cambiumd: listening on http://%s:%d\n", shown_host(opt).c_str(), port);
    std::fflush(stdout);
}

// Writes one byte to the supervisor's pipe (no-op without one); never blocks.
void beat(int fd, char c) {
    if (fd < 0) return;
    while (::write(fd, &c, 1) < 0 && errno == EINTR) {
    }
}

// The serving process: the Service on the inherited socket (opt.listen_fd) or its own.
// hb_fd: the pipe to the supervisor (-1 without one): 'R' once the service is open, 'h'
// every 0.5 s from the heartbeat thread, which also runs the watchdog.
int serve_process(cambium::http::ServiceOptions opt, int hb_fd) {
    // Signals go to one thread that sigwait()s (every other thread, the library's
    // included, inherits the blocked mask), so shutdown runs as ordinary code.
    sigset_t sigs;
    sigemptyset(&sigs);
    sigaddset(&sigs, SIGTERM);
    sigaddset(&sigs, SIGINT);
    pthread_sigmask(SIG_BLOCK, &sigs, nullptr);
    ::signal(SIGPIPE, SIG_IGN);

    std::atomic<bool> finished{false};
    std::atomic<cambium::http::Service*> watched{nullptr};
    // Heartbeat + watchdog: started first, so a slow cache scan at start-up still beats.
    std::thread heartbeat([&] {
        int n = 0;
        while (!finished.load()) {
            std::this_thread::sleep_for(std::chrono::milliseconds(100));
            cambium::http::Service* s = watched.load();
            if (s) {
                const std::string late = s->overdue_compute();
                if (!late.empty()) {
                    std::fprintf(stderr,
                                 "cambiumd: watchdog: %s, past the time budget + grace (%g s + %g s) and not "
                                 "cancellable: exiting (status %d) so that a fresh process serves\n",
                                 late.c_str(), opt.time_budget_s, opt.watchdog_grace_s, cambium::http::kWatchdogExit);
                    std::fflush(stderr);
                    ::_exit(cambium::http::kWatchdogExit);
                }
                if (s->fault_stall_heartbeat()) continue;  // test hook: the supervisor must notice
            }
            if (++n % 5 == 0) beat(hb_fd, 'h');
        }
    });
    auto fail = [&](int rc) {
        finished = true;
        heartbeat.join();
        return rc;
    };

    std::unique_ptr<cambium::http::Service> service;
    int port = 0;
    try {
        service = std::make_unique<cambium::http::Service>(opt);
        port = service->bind();
    } catch (const std::exception& e) {
        std::fprintf(stderr, "cambiumd: %s\n", e.what());
        return fail(1);
    }
    watched = service.get();
    if (hb_fd < 0) print_listening(opt, port);
    else beat(hb_fd, 'R');
    std::fprintf(stderr,
                 "cambiumd: cache %s (memory %llu bytes, disk %llu bytes), %u workers, queue %u, %u http threads%s\n",
                 opt.cache_dir.c_str(), (unsigned long long)opt.cache_memory_bytes,
                 (unsigned long long)opt.cache_disk_bytes, opt.workers, opt.queue, opt.http_threads,
                 opt.supervised ? (", serving process " + std::to_string(::getpid())).c_str() : "");

    if (opt.http_threads <= opt.max_waiting)
        std::fprintf(stderr,
                     "cambiumd: warning: --http-threads %u <= --max-waiting %u: requests waiting on computes can "
                     "hold every connection thread and delay /healthz\n",
                     opt.http_threads, opt.max_waiting);

    std::thread signals([&service, &finished, sigs] {
        bool first = true;
        for (;;) {
            int sig = 0;
            if (sigwait(&sigs, &sig) != 0 || finished.load()) return;
            if (!first) _exit(1);
            first = false;
            std::fprintf(stderr, "cambiumd: %s: shutting down (again to exit now)\n",
                         sig == SIGINT ? "SIGINT" : "SIGTERM");
            service->stop();
        }
    });

    const int rc = service->serve();
    finished = true;
    kill(getpid(), SIGTERM);  // wakes the signal thread, which now returns
    signals.join();
    heartbeat.join();
    watched = nullptr;
    service.reset();
    std::fprintf(stderr, "cambiumd: stopped\n");
    return rc;
}

// A listening TCP socket on host:port (port 0: a free one); -1 with *err set on failure.
int listen_socket(const std::string& host, int port, int* bound_port, std::string* err) {
    addrinfo hints{};
    hints.ai_family = AF_UNSPEC;
    hints.ai_socktype = SOCK_STREAM;
    hints.ai_flags = AI_PASSIVE | AI_NUMERICSERV;
    addrinfo* res = nullptr;
    const std::string service = std::to_string(port);
    if (int rc = ::getaddrinfo(host.c_str(), service.c_str(), &hints, &res); rc != 0) {
        *err = "cannot resolve " + host + ": " + gai_strerror(rc);
        return -1;
    }
    int fd = -1;
    *err = "cannot bind " + host + ":" + service + " (in use, or not an address of this machine)";
    for (addrinfo* a = res; a; a = a->ai_next) {
        fd = ::socket(a->ai_family, a->ai_socktype | SOCK_CLOEXEC, a->ai_protocol);
        if (fd < 0) continue;
        int yes = 1;
        // SO_REUSEADDR only: SO_REUSEPORT would let a second cambiumd share the port.
        ::setsockopt(fd, SOL_SOCKET, SO_REUSEADDR, &yes, sizeof yes);
        ::setsockopt(fd, IPPROTO_TCP, TCP_NODELAY, &yes, sizeof yes);
        if (a->ai_family == AF_INET6) ::setsockopt(fd, IPPROTO_IPV6, IPV6_V6ONLY, &yes, sizeof yes);
        if (::bind(fd, a->ai_addr, a->ai_addrlen) == 0 && ::listen(fd, SOMAXCONN) == 0) break;
        ::close(fd);
        fd = -1;
    }
    ::freeaddrinfo(res);
    if (fd < 0) return -1;
    sockaddr_storage ss{};
    socklen_t len = sizeof ss;
    ::getsockname(fd, reinterpret_cast<sockaddr*>(&ss), &len);
    *bound_port = ntohs(ss.ss_family == AF_INET6 ? reinterpret_cast<sockaddr_in6*>(&ss)->sin6_port
                                                 : reinterpret_cast<sockaddr_in*>(&ss)->sin_port);
    return fd;
}

const char* signal_name(int sig) {
    const char* d = sigdescr_np(sig);
    return d ? d : "unknown signal";
}

// The supervisor's signals (SIGTERM, SIGINT, SIGCHLD) blocked and read from a signalfd;
// `old` gets the mask before, for the serving process. -1 (reported) on failure.
int supervisor_signalfd(sigset_t* old) {
    sigset_t sigs;
    sigemptyset(&sigs);
    sigaddset(&sigs, SIGTERM);
    sigaddset(&sigs, SIGINT);
    sigaddset(&sigs, SIGCHLD);
    sigprocmask(SIG_BLOCK, &sigs, old);
    const int sfd = ::signalfd(-1, &sigs, SFD_CLOEXEC | SFD_NONBLOCK);
    ::signal(SIGPIPE, SIG_IGN);  // stdout may be a pipe its reader closed after the first line
    if (sfd < 0) std::fprintf(stderr, "cambiumd: signalfd: %s\n", std::strerror(errno));
    return sfd;
}

// The serving process's environment: this one's, less any kServingVar, plus kServingVar
// naming the inherited descriptors and the restart counts so far.
std::vector<std::string> serving_environment(const cambium::http::ServiceOptions& opt, int lfd, int hb_write) {
    std::vector<std::string> env_s;
    for (char** e = environ; *e; ++e)
        if (std::strncmp(*e, kServingVar, std::strlen(kServingVar)) != 0 || (*e)[std::strlen(kServingVar)] != '=')
            env_s.push_back(*e);
    env_s.push_back(std::string(kServingVar) + "=" + std::to_string(lfd) + ":" + std::to_string(hb_write) + ":" +
                    std::to_string(opt.restarts_crash) + ":" + std::to_string(opt.restarts_watchdog) + ":" +
                    std::to_string(opt.restarts_heartbeat) + ":" + std::to_string(opt.restarts_exit));
    return env_s;
}

// Forks and execs the serving process (this program again: a fresh process, no library
// state or threads copied from this one) with the listening socket and the heartbeat
// pipe's write end. Returns its pid, or -1 when fork fails. Only async-signal-safe calls
// happen in the child: everything it needs is built before.
pid_t spawn_serving(char** argv, char* const* envp, int lfd, int hb_write, const sigset_t& old, pid_t self) {
    const pid_t pid = ::fork();
    if (pid != 0) return pid;
    ::prctl(PR_SET_PDEATHSIG, SIGKILL);  // dies with the supervisor, whatever kills it (kept by exec)
    if (::getppid() != self) ::_exit(1);
    // Its own process group: a terminal's Ctrl-C reaches the supervisor only, which
    // forwards it once (two SIGINTs would mean "exit at once").
    ::setpgid(0, 0);
    ::fcntl(lfd, F_SETFD, 0);    // inherited across exec
    ::fcntl(hb_write, F_SETFD, 0);
    sigprocmask(SIG_SETMASK, &old, nullptr);
    ::execve("/proc/self/exe", argv, envp);
    ::_exit(127);
}

// What the supervisor knows across serving processes.
struct SupervisorState {
    bool printed = false;   // the "listening" line, printed at the first ready serving process
    bool shutting = false;  // a SIGTERM or SIGINT came and was forwarded
};

// How one serving process ended.
struct Ended {
    int status = 0;              // as waitpid gives it
    bool killed_silent = false;  // the supervisor SIGKILLed it for missing heartbeats
};

// Watches the serving process `pid`, started at `born`, until it exits: its heartbeats
// (and its 'R' when ready: the listening line) on the pipe's read end, signals
// (forwarded), and the heartbeat timeout (SIGKILL).
Ended watch_serving(const cambium::http::ServiceOptions& opt, int port, int sfd, int hb_read, pid_t pid,
                    Clock::time_point born, SupervisorState& st) {
    Ended end;
    Clock::time_point last_beat = born;
    bool pipe_open = true, exited = false;
    while (!exited) {
        pollfd p[2] = {{sfd, POLLIN, 0}, {pipe_open ? hb_read : -1, POLLIN, 0}};
        ::poll(p, 2, 200);
        if (p[1].revents) {
            char buf[256];
            const ssize_t n = ::read(hb_read, buf, sizeof buf);
            if (n > 0) {
                last_beat = Clock::now();
                for (ssize_t i = 0; i < n; ++i)
                    if (buf[i] == 'R') {
                        if (!st.printed) print_listening(opt, port);
                        st.printed = true;
                    }
            } else if (n == 0 || errno != EINTR) {
                pipe_open = false;  // it exited (or is exiting): SIGCHLD follows
            }
        }
        if (p[0].revents & POLLIN) {
            signalfd_siginfo si;
            while (::read(sfd, &si, sizeof si) == ssize_t(sizeof si)) {
                if (si.ssi_signo == SIGTERM || si.ssi_signo == SIGINT) {
                    if (!st.shutting)
                        std::fprintf(stderr, "cambiumd: supervisor: %s: stopping the serving process %d\n",
                                     si.ssi_signo == SIGINT ? "SIGINT" : "SIGTERM", int(pid));
                    st.shutting = true;
                    ::kill(pid, int(si.ssi_signo));  // a second one makes it exit at once
                }
            }
            if (::waitpid(pid, &end.status, WNOHANG) == pid) exited = true;
        }
        if (!exited && !st.shutting && !end.killed_silent &&
            Clock::now() - last_beat > std::chrono::duration<double>(opt.heartbeat_timeout_s)) {
            std::fprintf(stderr, "cambiumd: supervisor: serving process %d sent no heartbeat for %g s: SIGKILL\n",
                         int(pid), opt.heartbeat_timeout_s);
            ::kill(pid, SIGKILL);
            end.killed_silent = true;
        }
        if (!exited && !pipe_open && ::waitpid(pid, &end.status, WNOHANG) == pid) exited = true;
    }
    return end;
}

// Why a serving process that is restarted ended (its restart count in `opt` incremented):
// the reason's label and a phrase for the log.
std::pair<const char*, std::string> restart_reason(const Ended& end, cambium::http::ServiceOptions& opt) {
    const bool by_signal = WIFSIGNALED(end.status);
    const int code = WIFEXITED(end.status) ? WEXITSTATUS(end.status) : -1;
    if (end.killed_silent && by_signal) {
        ++opt.restarts_heartbeat;
        return {"heartbeat", "stopped heartbeating and was killed"};
    }
    if (by_signal) {
        ++opt.restarts_crash;
        const int sig = WTERMSIG(end.status);
        return {"crash", std::string("was killed by signal ") + std::to_string(sig) + " (" + signal_name(sig) + ")"};
    }
    if (code == cambium::http::kWatchdogExit) {
        ++opt.restarts_watchdog;
        return {"watchdog", "was ended by its watchdog (a compute stuck past its time budget)"};
    }
    ++opt.restarts_exit;
    return {"exit", "exited with status " + std::to_string(code)};
}

// Waits `backoff` seconds before a restart, still answering signals: true when a SIGTERM
// or SIGINT came meanwhile (which ends the supervisor).
bool stopped_during_backoff(int sfd, double backoff) {
    const Clock::time_point until = Clock::now() + std::chrono::duration_cast<Clock::duration>(
                                                       std::chrono::duration<double>(backoff));
    while (Clock::now() < until) {
        pollfd p{sfd, POLLIN, 0};
        ::poll(&p, 1, 50);
        signalfd_siginfo si;
        while ((p.revents & POLLIN) && ::read(sfd, &si, sizeof si) == ssize_t(sizeof si))
            if (si.ssi_signo == SIGTERM || si.ssi_signo == SIGINT) return true;
    }
    return false;
}

// The supervisor. Returns the process exit status (or, in a forked serving process, never).
int supervise(cambium::http::ServiceOptions opt, char** argv) {
    int port = 0;
    std::string err;
    const int lfd = listen_socket(opt.host, opt.port, &port, &err);
    if (lfd < 0) {
        std::fprintf(stderr, "cambiumd: %s\n", err.c_str());
        return 1;
    }
    sigset_t old;
    const int sfd = supervisor_signalfd(&old);
    if (sfd < 0) return 1;
    const pid_t self = ::getpid();
    SupervisorState st;
    double backoff = 0.1;
    unsigned restarts = 0;

    for (;;) {
        int hb[2];
        if (::pipe2(hb, O_CLOEXEC) != 0) {
            std::fprintf(stderr, "cambiumd: pipe: %s\n", std::strerror(errno));
            return 1;
        }
        std::vector<std::string> env_s = serving_environment(opt, lfd, hb[1]);
        std::vector<char*> envp;
        for (std::string& e : env_s) envp.push_back(e.data());
        envp.push_back(nullptr);
        const pid_t pid = spawn_serving(argv, envp.data(), lfd, hb[1], old, self);
        if (pid < 0) {
            std::fprintf(stderr, "cambiumd: fork: %s\n", std::strerror(errno));
            return 1;
        }
        ::close(hb[1]);
        const Clock::time_point born = Clock::now();
        const Ended end = watch_serving(opt, port, sfd, hb[0], pid, born, st);
        ::close(hb[0]);
        const bool by_signal = WIFSIGNALED(end.status);
        const int code = WIFEXITED(end.status) ? WEXITSTATUS(end.status) : -1;
        if (st.shutting) return by_signal ? 1 : code;
        // 0 (stopped) and 1 (start-up failure: cache folder, OpenCL) are final, as for a
        // single process; restarting would not help.
        if (!by_signal && (code == 0 || code == 1)) return code;
        const auto [reason, what] = restart_reason(end, opt);
        if (Clock::now() - born > std::chrono::seconds(30)) backoff = 0.1;
        ++restarts;
        std::fprintf(stderr, "cambiumd: supervisor: serving process %d %s; restart %u (%s) in %.1f s\n", int(pid),
                     what.c_str(), restarts, reason, backoff);
        std::fflush(stderr);
        // The test fault hook fires in the first serving process only.
        ::unsetenv("CAMBIUM_FAULT");
        if (stopped_during_backoff(sfd, backoff)) return 0;
        backoff = std::min(backoff * 2, 5.0);
    }
}

}  // namespace

int main(int argc, char** argv) {
    cambium::enable_huge_pages(argv);

    cambium::http::ServiceOptions opt;
    try {
        opt = cambium::http::parse_options(argc, argv);
    } catch (const cambium::http::OptionError& e) {
        std::fprintf(stderr, "cambiumd: %s\n\n%s", e.what(), cambium::http::usage_text().c_str());
        return 2;
    }
    if (opt.help) {
        std::fputs(cambium::http::usage_text().c_str(), stdout);
        return 0;
    }
    if (opt.version) {
        std::printf("cambiumd %s\n", CAMBIUM_VERSION);
        return 0;
    }
    // A serving process started by the supervisor (fds and restart counts in kServingVar).
    if (const char* v = std::getenv(kServingVar)) {
        int lfd = -1, hb = -1;
        unsigned long long c = 0, w = 0, h = 0, x = 0;
        if (std::sscanf(v, "%d:%d:%llu:%llu:%llu:%llu", &lfd, &hb, &c, &w, &h, &x) != 6 || lfd < 0 || hb < 0) {
            std::fprintf(stderr, "cambiumd: bad %s=%s\n", kServingVar, v);
            return 1;
        }
        ::unsetenv(kServingVar);
        ::fcntl(lfd, F_SETFD, FD_CLOEXEC);
        ::fcntl(hb, F_SETFD, FD_CLOEXEC);
        ::fcntl(hb, F_SETFL, O_NONBLOCK);
        opt.listen_fd = lfd;
        opt.supervised = true;
        opt.restarts_crash = c;
        opt.restarts_watchdog = w;
        opt.restarts_heartbeat = h;
        opt.restarts_exit = x;
        return serve_process(opt, hb);
    }
    if (!opt.supervise) return serve_process(opt, -1);
    return supervise(opt, argv);
}
