# HTTP layer: cambiumd's REST API over cpp-httplib (the only code that includes httplib.h).
# proto/openapi.json is embedded at build time (and must parse as JSON to build), served
# at GET /openapi.json.
set(_openapi_src ${PROJECT_SOURCE_DIR}/proto/openapi.json)
set(_openapi_cpp ${CMAKE_CURRENT_BINARY_DIR}/openapi_json.cpp)
add_custom_command(
  OUTPUT ${_openapi_cpp}
  COMMAND Python3::Interpreter ${PROJECT_SOURCE_DIR}/cmake/embed_file.py --json
          ${_openapi_src} ${_openapi_cpp} cambium::http::embedded openapi
  DEPENDS ${_openapi_src} ${PROJECT_SOURCE_DIR}/cmake/embed_file.py
  COMMENT "Embedding proto/openapi.json")

# The spec schema it references is served beside it (GET /spec-v1.schema.json).
set(_schema_src ${PROJECT_SOURCE_DIR}/proto/spec-v1.schema.json)
set(_schema_cpp ${CMAKE_CURRENT_BINARY_DIR}/spec_schema_json.cpp)
add_custom_command(
  OUTPUT ${_schema_cpp}
  COMMAND Python3::Interpreter ${PROJECT_SOURCE_DIR}/cmake/embed_file.py --json
          ${_schema_src} ${_schema_cpp} cambium::http::embedded spec_schema
  DEPENDS ${_schema_src} ${PROJECT_SOURCE_DIR}/cmake/embed_file.py
  COMMENT "Embedding proto/spec-v1.schema.json")

add_library(cambium_http STATIC
  service.cpp options.cpp metrics.cpp worker_pool.cpp field_query.cpp json_body.cpp watchdog.cpp
  ${_openapi_cpp} ${_schema_cpp})
target_link_libraries(cambium_http
  PUBLIC cambium_engine cambium_cache cambium_batch Threads::Threads
  PRIVATE PkgConfig::HTTPLIB)
