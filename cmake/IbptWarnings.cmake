# ibpt_warnings: the warning flags of every target of the project, with
# -Werror unless IBPT_WERROR is OFF (CI builds with it on).
add_library(ibpt_warnings INTERFACE)
target_compile_options(ibpt_warnings INTERFACE -Wall -Wextra $<$<BOOL:${IBPT_WERROR}>:-Werror>)
# _GNU_SOURCE: the project uses POSIX and GNU extensions of glibc (pipe2,
# memmem, strcasestr) throughout.
target_compile_definitions(ibpt_warnings INTERFACE _GNU_SOURCE)

# Links ibpt_warnings into every compiled target defined under `dir`.
function(ibpt_apply_warnings dir)
  get_property(targets DIRECTORY ${dir} PROPERTY BUILDSYSTEM_TARGETS)
  foreach(t ${targets})
    get_target_property(type ${t} TYPE)
    if(type MATCHES "^(EXECUTABLE|STATIC_LIBRARY|SHARED_LIBRARY|MODULE_LIBRARY|OBJECT_LIBRARY)$")
      target_link_libraries(${t} PRIVATE ibpt_warnings)
    endif()
  endforeach()
  get_property(subdirs DIRECTORY ${dir} PROPERTY SUBDIRECTORIES)
  foreach(s ${subdirs})
    ibpt_apply_warnings(${s})
  endforeach()
endfunction()
