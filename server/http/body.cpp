#include "http/body.hpp"

#include <algorithm>

#include "http/respond.hpp"

namespace cambium::http {

Problem too_large(uint64_t len, uint64_t limit) {
    return problem(413, "body-too-large", "Request body too large",
                   (len == UINT64_MAX ? std::string("the request body exceeds")
                                      : std::to_string(len) + " bytes of body exceed") +
                       " the limit of " + std::to_string(limit) + " bytes");
}

bool BodyReservation::add(uint64_t n, uint64_t budget) {
    if (total_.fetch_add(n) + n > budget) {
        total_.fetch_sub(n);
        return false;
    }
    held_ += n;
    return true;
}

bool read_body(ServiceState& st, const GuardedServer& server, const httplib::Request& req, httplib::Response& res,
               const httplib::ContentReader& reader, std::string& body, BodyReservation& reservation) {
    const uint64_t limit = st.opt.max_body_bytes;
    const uint64_t budget = 4 * limit;
    const uint64_t drain_limit = limit + std::min<uint64_t>(limit, 16ull << 20);
    uint64_t total = 0;
    bool busy = false;
    const uint64_t declared = declared_length(req);
    if (declared > 0 && declared <= limit) {
        if (!reservation.add(declared, budget)) busy = true;
        else body.reserve(size_t(declared));
    }
    const bool ok = !busy && reader([&](const char* data, size_t n) {
        total += n;
        if (total <= limit) {
            if (total > reservation.held() && !reservation.add(total - reservation.held(), budget)) {
                busy = true;
                return false;
            }
            body.append(data, n);
            return true;
        }
        if (!body.empty()) std::string().swap(body);
        return total <= drain_limit;
    });
    if (busy) {
        res.headers.clear();
        st.send_unavailable(res, Reject::bodies_in_flight,
                            "request bodies in progress hold " + std::to_string(st.body_bytes.load()) + " bytes (limit " +
                                std::to_string(budget) + ")",
                            1);
        close_after(res);
        return false;
    }
    if (ok && total <= limit) return true;
    const bool over = total > limit || res.status == 413;
    res.headers.clear();
    if (auto cut = server.cutoff_problem(GuardedServer::current_cutoff())) {
        send_problem(res, *cut, false);  // a body too slow, or a chunk line too long
    } else if (over) {
        send_problem(res, too_large(total > limit ? (declared > limit ? declared : UINT64_MAX) : declared, limit), false);
    } else {
        send_problem(res, problem(400, "bad-request", "Bad request", "the request body could not be read"), false);
    }
    if (!ok) close_after(res);
    return false;
}

}  // namespace cambium::http
