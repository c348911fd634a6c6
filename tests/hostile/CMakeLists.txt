# The hostile HTTP suite: a real cambiumd on 127.0.0.1 under attack (deep JSON, huge
# numbers and arrays, bodies over the limit, never-ending chunked bodies, slowloris,
# many ranges, path traversal, header floods, wrong methods and types, L-system bombs,
# too many connections). Every answer is a 4xx problem+json or a closed connection,
# the daemon stays up and its RSS within a bound.
cambium_test(test_hostile SOURCES test_hostile.cpp raw.cpp ../http/daemon.cpp
             LIBS PkgConfig::HTTPLIB nlohmann_json::nlohmann_json)
add_dependencies(test_hostile cambiumd)
