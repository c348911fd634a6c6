// The handlers of cambiumd's routes (routes.hpp), by resource; service.cpp maps each row
// of the route table to one of them. POST handlers get the body read and bounded
// (body.hpp) and may throw cambium::Problem, answered as problem+json with its pointer.
//
//   assets.cpp      GET /v1/assets/{key}.{ext}; POST /v1/meshes, /v1/volumes,
//                   /v1/previews, /v1/flows, /v1/impostors (choose the answer, key, cache
//                   or the gate)
//   operations.cpp  POST /v1/batches; GET /v1/operations[/{id}], DELETE /v1/operations/{id}
//   queries.cpp     POST /v1/field, /v1/skeletons (no grid, no cache)
//   status.cpp      /healthz, /readyz, /metrics, /v1/species, the documents, the viewer
#pragma once
#include <string>

#include <httplib.h>

#include "http/guard.hpp"
#include "http/state.hpp"

namespace cambium::http {

using httplib::Request;
using httplib::Response;

// What an output route makes.
enum class OutputKind { mesh, volume, preview };

void get_asset(ServiceState& st, const Request& req, Response& res);
void post_output(ServiceState& st, const Request& req, Response& res, std::string& body, OutputKind kind);
void post_flow(ServiceState& st, const Request& req, Response& res, std::string& body);
void post_impostor(ServiceState& st, const Request& req, Response& res, std::string& body);

void post_batch(ServiceState& st, const Request& req, Response& res, std::string& body);
void operation(ServiceState& st, const Request& req, Response& res);

void post_field(ServiceState& st, const Request& req, Response& res, std::string& body);
void post_skeletons(ServiceState& st, const Request& req, Response& res, std::string& body);

void get_healthz(Response& res);
void get_readyz(ServiceState& st, Response& res);
void get_metrics(ServiceState& st, const GuardedServer& server, Response& res);
void get_species(const Request& req, Response& res);
void get_document(const Request& req, Response& res);  // /openapi.json, /spec-v1.schema.json
void get_web_ui(const Request& req, Response& res);

}  // namespace cambium::http
