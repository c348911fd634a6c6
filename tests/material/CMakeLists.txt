# Bark material maps (server/material): periodic, deterministic, shaped by the bark's params.
cambium_test(test_bark_maps SOURCES test_bark_maps.cpp LIBS cambium_material cambium_preview)
