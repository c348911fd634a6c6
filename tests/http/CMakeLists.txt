# cambiumd end to end: every test starts a real cambiumd on 127.0.0.1 (a port it picks)
# with its own temporary cache folder.
find_package(ZLIB REQUIRED)
cambium_test(test_http SOURCES test_http.cpp daemon.cpp LIBS PkgConfig::HTTPLIB nlohmann_json::nlohmann_json ZLIB::ZLIB)
add_dependencies(test_http cambiumd cambium)

# proto/openapi.json lints with Redocly CLI (npm, pinned by package-lock.json) with no errors.
add_test(NAME http_openapi_lint COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/openapi_lint.sh ${PROJECT_BINARY_DIR} ${PROJECT_SOURCE_DIR})
set_tests_properties(http_openapi_lint PROPERTIES TIMEOUT 600)

# Batch operations end to end (POST /v1/batches, /v1/operations, restart, two devices).
cambium_test(test_batches SOURCES test_batches.cpp daemon.cpp LIBS PkgConfig::HTTPLIB nlohmann_json::nlohmann_json cambium_encode)
add_dependencies(test_batches cambiumd cambium)
target_compile_definitions(test_batches PRIVATE
  CAMBIUM_VALIDATE_GLTF_SCRIPT="${PROJECT_SOURCE_DIR}/tests/encode/validate_gltf.mjs")
# Content negotiation, ranges and conditional requests as pure functions (http/negotiate.hpp).
cambium_test(test_negotiate SOURCES test_negotiate.cpp LIBS cambium_http)
# The route table against proto/openapi.json, matching, Allow and metric labels.
cambium_test(test_routes SOURCES test_routes.cpp LIBS cambium_http)
