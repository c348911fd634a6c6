// Batch operations (AIP-151): submit a forest, read, list and cancel operations.
#include <algorithm>
#include <cstdio>

#include "http/handlers.hpp"
#include "http/json_body.hpp"
#include "http/respond.hpp"

namespace cambium::http {

using nlohmann::json;

namespace {

// The token of "Authorization: Bearer <token>" (RFC 6750; scheme case-insensitive).
bool bearer(const Request& req, std::string& token) {
    if (req.get_header_value_count("Authorization") != 1) return false;
    const std::string v = req.get_header_value("Authorization");
    if (v.size() < 8 || !std::equal(v.begin(), v.begin() + 7, "bearer ", [](char a, char b) {
            return std::tolower(static_cast<unsigned char>(a)) == b;
        }))
        return false;
    size_t b = 7;
    while (b < v.size() && v[b] == ' ') ++b;
    size_t e = v.size();
    while (e > b && v[e - 1] == ' ') --e;
    token = v.substr(b, e - b);
    return !token.empty();
}

void unauthorized(Response& res, const std::string& detail) {
    res.set_header("WWW-Authenticate", "Bearer realm=\"cambium\"");
    send_problem(res, problem(401, "unauthorized", "Unauthorized", detail), false);
}

// The operators' token (--admin-token-file): 401 without a bearer token, 403 with another;
// true when it is the operators'.
bool operator_authorized(const ServiceState& st, const Request& req, Response& res) {
    std::string token;
    if (!bearer(req, token)) {
        unauthorized(res, "this needs Authorization: Bearer <the operators' token>");
        return false;
    }
    if (!batch::token_matches(st.admin_token_sha256, token)) {
        send_problem(res, problem(403, "forbidden", "Forbidden", "the token is not the operators' token"), false);
        return false;
    }
    return true;
}

// GET /v1/operations?page_size=N&page_token=T (AIP-158): newest first, this replica's
// operations and (with --redis) the shared ones merged; page_size 0 or absent is 50,
// beyond 1000 it is 1000; "next_page_token" while more remain.
void list_operations(ServiceState& st, const Request& req, Response& res) {
    size_t page_size = 50;
    if (req.has_param("page_size")) {
        const std::string v = req.get_param_value("page_size");
        long long n = -1;
        if (!v.empty() && v.size() <= 9 && std::all_of(v.begin(), v.end(), [](char c) { return c >= '0' && c <= '9'; }))
            n = std::stoll(v);
        if (n < 0) {
            send_problem(res, problem(400, "invalid-argument", "Invalid argument",
                                      "page_size must be a non-negative integer, got \"" + v.substr(0, 40) + "\""),
                         false);
            return;
        }
        page_size = n == 0 ? 50 : std::min<size_t>(size_t(n), 1000);
    }
    batch::ListCursor cursor;
    const bool paged = req.has_param("page_token") && !req.get_param_value("page_token").empty();
    if (paged && !batch::parse_page_token(req.get_param_value("page_token"), cursor)) {
        send_problem(res, problem(400, "invalid-argument", "Invalid argument",
                                  "page_token is not one this service gave (take next_page_token as it is)"),
                     false);
        return;
    }
    // One more than the page: whether a next page exists.
    std::vector<batch::ListedOperation> all = st.batches->list_page(paged ? &cursor : nullptr, page_size + 1);
    if (st.shared) {
        try {
            for (auto& o : st.shared->list_page(paged ? &cursor : nullptr, page_size + 1)) all.push_back(std::move(o));
        } catch (const std::exception&) {
            // Redis unavailable: this replica's own operations only
        }
    }
    // Local and shared operations are disjoint (a batch is submitted to one or the other).
    std::sort(all.begin(), all.end(), [](const auto& a, const auto& b) {
        return batch::listed_before(a.create_time, a.id, b.create_time, b.id);
    });
    json ops = json::array();
    const size_t n = std::min(page_size, all.size());
    for (size_t i = 0; i < n; ++i) ops.push_back(std::move(all[i].op));
    json out = {{"operations", ops}};
    if (all.size() > page_size) out["next_page_token"] = batch::page_token({all[n - 1].create_time, all[n - 1].id});
    send_json(res, 200, out);
}

}  // namespace

// POST /v1/batches: a forest scene, planned (422 naming the JSON pointer, 503 past the
// planning deadline) and persisted before the answer: 202 with the operation, its
// Location and its cancel_token.
void post_batch(ServiceState& st, const Request&, Response& res, std::string& body) {
    auto doc = std::make_shared<const json>(parse_body(body));
    std::string().swap(body);
    if (!st.engine_or_503(res)) return;
    const batch::PlanResult planned = st.batches->plan(doc);  // on the planner's threads
    json op;
    bool submitted = false;
    if (st.shared) {
        try {
            op = st.shared->submit(*doc, planned.plan);  // any replica can answer it and take its trees
            submitted = true;
        } catch (const batch::SharedBatches::Unavailable& e) {
            std::fprintf(stderr, "cambiumd: %s: the batch runs on this replica alone\n", e.what());
        }
    }
    if (!submitted) op = st.batches->submit(*doc, planned);
    const std::string id = op["name"].get<std::string>().substr(std::char_traits<char>::length("operations/"));
    res.set_header("Location", "/v1/operations/" + id);
    res.set_header("Server-Timing", "plan-queue;dur=" + fmt_ms(planned.wait_ms) + ", plan;dur=" + fmt_ms(planned.ms) +
                                        ";desc=\"" + std::to_string(planned.work) + " work units\"");
    res.set_header("Cache-Control", "no-store");
    send_json(res, 202, op);
}

// GET /v1/operations (the operators' list), GET and DELETE /v1/operations/{id} (DELETE
// cancels, with the batch's cancel_token or the operators' token: the operation ends with
// error code 1, CANCELLED, and stays readable until it expires).
void operation(ServiceState& st, const Request& req, Response& res) {
    res.set_header("Cache-Control", "no-store");
    if (!st.engine.load()) {
        st.send_unavailable(res, Reject::not_ready, "the OpenCL kernels are being built", 1);
        return;
    }
    if (req.path == "/v1/operations") {
        if (st.admin_token_sha256.empty()) {
            send_problem(res, problem(403, "forbidden", "Forbidden",
                                      "listing operations is for operators: cambiumd was started without "
                                      "--admin-token-file"),
                         false);
            return;
        }
        if (!operator_authorized(st, req, res)) return;
        list_operations(st, req, res);
        return;
    }
    const std::string id = req.path.substr(std::char_traits<char>::length("/v1/operations/"));
    if (!batch::BatchManager::valid_id(id)) {
        send_problem(res, not_found("operations are /v1/operations/<32 lowercase hex>"), false);
        return;
    }
    std::string token;
    bool admin = false;
    const bool cancel = req.method == "DELETE";
    if (cancel) {
        if (!bearer(req, token)) {
            unauthorized(res, "DELETE needs Authorization: Bearer <the cancel_token of the batch's 202 answer>");
            return;
        }
        admin = !st.admin_token_sha256.empty() && batch::token_matches(st.admin_token_sha256, token);
    }
    std::optional<json> op;
    try {
        op = cancel ? st.batches->cancel(id, token, admin) : st.batches->get(id);
        if (!op && st.shared) {
            try {
                op = cancel ? st.shared->cancel(id, token, admin) : st.shared->get(id);
            } catch (const Problem&) {
                throw;
            } catch (const std::exception& e) {
                st.send_unavailable(res, Reject::not_ready,
                                    std::string("shared batch operations are unavailable: ") + e.what(), 2);
                return;
            }
        }
    } catch (const Problem& p) {  // 403: not this operation's token
        send_problem(res, p, false);
        return;
    }
    if (!op) {
        send_problem(res, not_found("no operation " + id + " (unknown or expired)"), false);
        return;
    }
    send_json(res, 200, *op);
}

}  // namespace cambium::http
