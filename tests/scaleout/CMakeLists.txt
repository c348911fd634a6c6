# Scale-out with real processes: cambiumd replicas, redis-server, nginx, Prometheus.
cambium_test(test_scaleout SOURCES test_scaleout.cpp ../http/daemon.cpp LIBS PkgConfig::HTTPLIB nlohmann_json::nlohmann_json)
add_dependencies(test_scaleout cambiumd)
