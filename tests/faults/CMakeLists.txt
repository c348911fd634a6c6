# Faults end to end (run as root: the tests mount tmpfs folders and fail, not skip, when
# they cannot): kill -9 in the middle of cache writes, a full disk, a read-only cache
# folder, a hung / crashing kernel and a silent serving process under the supervisor.
cambium_test(test_faults SOURCES test_faults.cpp ${PROJECT_SOURCE_DIR}/tests/http/daemon.cpp
  LIBS PkgConfig::HTTPLIB nlohmann_json::nlohmann_json cambium_skeleton cambium_cache)
target_include_directories(test_faults PRIVATE ${PROJECT_SOURCE_DIR}/tests/http)
add_dependencies(test_faults cambiumd)
