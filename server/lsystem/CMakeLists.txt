# Parametric L-systems (ABOP / cpfg notation): expressions, module strings, productions,
# bounded rewriting. Standard library + cambium::Problem only.
add_library(cambium_lsystem STATIC lsystem.cpp turtle.cpp)
target_link_libraries(cambium_lsystem PUBLIC cambium_core)
