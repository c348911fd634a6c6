// Queries that sample no grid and cache nothing: the field at points, the skeleton.
#include <cmath>
#include <thread>

#include "core/timing.hpp"
#include "http/handlers.hpp"
#include "http/json_body.hpp"
#include "http/respond.hpp"
#include "skeleton/skeleton.hpp"

namespace cambium::http {

using nlohmann::json;

namespace {

Problem invalid_request(const std::string& detail, const std::string& pointer) {
    return problem(422, "invalid-request", "Invalid request", detail, pointer);
}

// The "points" of a field query: at most --max-points finite [x, y, z] within the
// coordinate limit (Problem 422 naming the point's pointer otherwise).
std::vector<std::array<double, 3>> parse_points(const ServiceState& st, const json& doc) {
    auto it = doc.find("points");
    if (it == doc.end()) throw invalid_request("missing required field \"points\"", "/points");
    if (!it->is_array())
        throw invalid_request(std::string("points must be an array of [x, y, z], got ") + it->type_name(), "/points");
    if (it->size() > st.opt.max_points)
        throw problem(422, "limit-exceeded", "Limit exceeded",
                      std::to_string(it->size()) + " points exceed the limit of " + std::to_string(st.opt.max_points),
                      "/points");
    std::vector<std::array<double, 3>> points;
    points.reserve(it->size());
    for (size_t i = 0; i < it->size(); ++i) {
        const json& p = (*it)[i];
        const std::string ptr = "/points/" + std::to_string(i);
        if (!p.is_array() || p.size() != 3) throw invalid_request("a point must be an array of 3 numbers", ptr);
        std::array<double, 3> v{};
        for (size_t d = 0; d < 3; ++d) {
            const std::string at = ptr + "/" + std::to_string(d);
            if (!p[d].is_number()) throw invalid_request(std::string("must be a number, got ") + p[d].type_name(), at);
            v[d] = p[d].get<double>();
            if (!std::isfinite(v[d])) throw invalid_request("must be a finite number", at);
            if (std::fabs(v[d]) > st.limits.max_coordinate)
                throw problem(422, "limit-exceeded", "Limit exceeded",
                              "|coordinate| exceeds the limit of " + fmt_ms(st.limits.max_coordinate), at);
        }
        points.push_back(v);
    }
    return points;
}

}  // namespace

// POST /v1/field: the model's field, gradient and inside-ness at the request's points
// (Engine::sample_field, on the host), through the compute gate but never joined or cached.
void post_field(ServiceState& st, const Request&, Response& res, std::string& body) {
    json doc = parse_body(body);
    std::string().swap(body);
    if (!doc.is_object()) spec::parse(doc, st.gridless_limits());  // reports the top-level type
    auto points = std::make_shared<const std::vector<std::array<double, 3>>>(parse_points(st, doc));
    doc.erase("points");
    auto spec = std::make_shared<const spec::TreeSpec>(spec::parse(doc, st.gridless_limits()));
    doc = json();
    if (st.stopping.load()) {
        st.send_unavailable(res, Reject::shutting_down, "the server is shutting down", 1);
        return;
    }
    auto samples = std::make_shared<FieldSamples>();
    auto skeleton_hash = std::make_shared<std::string>();
    ComputeGate::OutcomePtr out = st.gate->await(
        {}, st.deadline(), res, [&st, spec, points, samples, skeleton_hash](ComputeGate::Outcome&, const CancelCheck&) {
            st.fault.in_compute();
            if (st.opt.debug_compute_delay_ms)
                std::this_thread::sleep_for(std::chrono::milliseconds(st.opt.debug_compute_delay_ms));
            const Clock::time_point t0 = Clock::now();
            *samples = Engine::sample_field(*spec, *points, skeleton_hash.get());
            st.metrics.observe_field_compute(ms_since(t0) * 1e-3, points->size());
        });
    if (!out) return;
    if (out->error) std::rethrow_exception(out->error);
    const FieldSamples& f = *samples;
    json grads = json::array();
    for (const auto& g : f.gradients) grads.push_back({g[0], g[1], g[2]});
    json inside = json::array();
    for (bool b : f.inside) inside.push_back(b);
    res.set_header("Cache-Control", "no-store");
    send_json(res, 200,
              {{"values", f.values},
               {"gradients", std::move(grads)},
               {"inside", std::move(inside)},
               {"iso", f.iso},
               {"skeleton_hash", *skeleton_hash},
               {"model", spec::model_type_name(spec->model.type)}});
}

// POST /v1/skeletons: the skeleton a spec resolves to (internodes, root, hash) and its
// species, without a field.
void post_skeletons(ServiceState& st, const Request&, Response& res, std::string& body) {
    json doc = parse_body(body);
    std::string().swap(body);
    const spec::TreeSpec s = spec::parse(doc, st.gridless_limits());
    doc = json();
    const Skeleton sk = Skeleton::from_spec(s);
    const auto& nodes = sk.internodes();
    json arr = json::array();
    for (const Internode& n : nodes) {
        json children = json::array();
        for (uint32_t c : n.children) children.push_back(nodes[c].id);
        arr.push_back({{"id", n.id},
                       {"parent", n.parent < 0 ? json(nullptr) : json(nodes[size_t(n.parent)].id)},
                       {"start", n.start},
                       {"end", n.end},
                       {"base_radius", n.base_radius},
                       {"tip_radius", n.tip_radius},
                       {"parent_t", n.parent_t},
                       {"continuation", n.continuation},
                       {"children", std::move(children)}});
    }
    res.set_header("Cache-Control", "no-store");
    json out = {{"skeleton", {{"internodes", std::move(arr)}, {"root", nodes.empty() ? json(nullptr) : json(nodes[sk.root()].id)}}},
                {"skeleton_hash", sk.hash()}};
    if (s.species)
        out["species"] = {{"name", s.species->name},
                          {"division", spec::division_name(s.species->division)},
                          {"bark", spec::bark_type_name(s.species->bark)}};
    send_json(res, 200, out);
}

}  // namespace cambium::http
