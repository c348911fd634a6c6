// cambiumd: the Cambium HTTP batch service (docs/http.md).
//   cambiumd [--listen HOST:PORT] [--cache-dir DIR] ...   (cambiumd --help lists every flag)
// Prints "cambiumd: listening on http://HOST:PORT" on stdout once the socket is bound
// (port 0 picks a free one). SIGTERM or SIGINT: graceful shutdown (readiness off,
// listener closed, requests in progress finished, exit 0); a second signal exits at once.
// Exit codes: 0 after a signal, 1 start-up failure (cache folder, bind, OpenCL),
// 2 bad flags.
#include <pthread.h>
#include <signal.h>
#include <unistd.h>

#include <atomic>
#include <cstdio>
#include <memory>
#include <thread>

#include "core/process_tuning.hpp"
#include "http/options.hpp"
#include "http/service.hpp"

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

    // Signals go to one thread that sigwait()s (every other thread, the library's
    // included, inherits the blocked mask), so shutdown runs as ordinary code.
    sigset_t sigs;
    sigemptyset(&sigs);
    sigaddset(&sigs, SIGTERM);
    sigaddset(&sigs, SIGINT);
    pthread_sigmask(SIG_BLOCK, &sigs, nullptr);

    std::unique_ptr<cambium::http::Service> service;
    int port = 0;
    try {
        service = std::make_unique<cambium::http::Service>(opt);
        port = service->bind();
    } catch (const std::exception& e) {
        std::fprintf(stderr, "cambiumd: %s\n", e.what());
        return 1;
    }
    const std::string host = opt.host.find(':') != std::string::npos ? "[" + opt.host + "]" : opt.host;
    std::printf("cambiumd: listening on http://%s:%d\n", host.c_str(), port);
    std::fflush(stdout);
    std::fprintf(stderr,
                 "cambiumd: cache %s (memory %llu bytes, disk %llu bytes), %u workers, queue %u, %u http threads\n",
                 opt.cache_dir.c_str(), (unsigned long long)opt.cache_memory_bytes,
                 (unsigned long long)opt.cache_disk_bytes, opt.workers, opt.queue, opt.http_threads);

    if (opt.http_threads <= opt.max_waiting)
        std::fprintf(stderr,
                     "cambiumd: warning: --http-threads %u <= --max-waiting %u: requests waiting on computes can "
                     "hold every connection thread and delay /healthz\n",
                     opt.http_threads, opt.max_waiting);

    std::atomic<bool> finished{false};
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
    service.reset();
    std::fprintf(stderr, "cambiumd: stopped\n");
    return rc;
}
