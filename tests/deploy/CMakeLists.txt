# deploy/: nginx front, kustomization and Kubernetes schemas and hardening, Dockerfile,
# systemd unit.
add_test(NAME deploy_lint COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/deploy_lint.sh ${PROJECT_BINARY_DIR} ${PROJECT_SOURCE_DIR})
# The same lint on deliberately broken copies of deploy/: each must fail, naming the fault.
add_test(NAME deploy_lint_negative
         COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/deploy_lint_negative.sh ${PROJECT_BINARY_DIR} ${PROJECT_SOURCE_DIR})
# Both install and use build/deploy-tools (npm ci): one at a time.
set_tests_properties(deploy_lint deploy_lint_negative PROPERTIES TIMEOUT 600 RESOURCE_LOCK deploy_tools)
