find_package(ZLIB REQUIRED)
cambium_test(test_engine SOURCES test_engine.cpp LIBS cambium_engine ZLIB::ZLIB)
# Wind-ready data (mesh/wind.hpp) on whole trees, their leaves and levels, both codecs.
cambium_test(test_wind SOURCES test_wind.cpp LIBS cambium_engine)
# "material": "bark" (issue 25): the bark maps as the .glb's wood material.
cambium_test(test_material SOURCES test_material.cpp LIBS cambium_engine)
# Golden values per output version (core/versions.hpp): fails when values change without a bump.
cambium_test(test_golden_values SOURCES test_golden_values.cpp LIBS cambium_engine)
cambium_test(test_texture_seams SOURCES test_texture_seams.cpp LIBS cambium_engine ZLIB::ZLIB)
# Ridge discolouration (issue 25 part 3, mesh/ridges.hpp): COLOR_0 darkened where the PCM acts.
cambium_test(test_ridges SOURCES test_ridges.cpp LIBS cambium_engine)

# Octahedral impostors as engine results and cached assets (issue 26 part 2).
cambium_test(test_impostor_asset SOURCES test_impostor_asset.cpp LIBS cambium_asset ZLIB::ZLIB)
