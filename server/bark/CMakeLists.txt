# Geometric bark (issue 8; seed 000 section 4): background quads and spotted / ribbon
# features on the particles of the flow.
add_library(cambium_bark STATIC bark.cpp bark.hpp)
target_link_libraries(cambium_bark PUBLIC cambium_flow cambium_model TBB::tbb)
