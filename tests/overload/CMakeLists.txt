# Overload end to end: a real cambiumd with few workers and a short queue; the excess of
# concurrent computes is refused at once with 503 + Retry-After while /healthz answers.
cambium_test(test_overload SOURCES test_overload.cpp ${PROJECT_SOURCE_DIR}/tests/http/daemon.cpp
  LIBS PkgConfig::HTTPLIB nlohmann_json::nlohmann_json)
target_include_directories(test_overload PRIVATE ${PROJECT_SOURCE_DIR}/tests/http)
add_dependencies(test_overload cambiumd)
