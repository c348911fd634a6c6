# Soak: a bounded mixed load against a real cambiumd (60 s in CI; the 10-minute run and
# its figures are in docs/security.md). Resources are read from /proc.
cambium_test(test_soak SOURCES test_soak.cpp ../http/daemon.cpp LIBS PkgConfig::HTTPLIB nlohmann_json::nlohmann_json)
add_dependencies(test_soak cambiumd)
