# SPDX-License-Identifier: BSD-3-Clause
# ballchain_lcm_python_messages(<out_dir> <lcm-gen> <files_var> <type.lcm>...)
#
# The Python LCM messages as the package `ballchain.msg`, in
# <out_dir>/ballchain/msg. lcm-gen names the Python package after the .lcm
# files' `package ballchain;`, which is the name of the Python package
# itself; the generated modules are self-contained (struct and io only, no
# lcm import, relative imports in __init__), so they move one level down
# unchanged. The C++ namespace and the type fingerprints are untouched.
# Sets <files_var> to the generated files (the custom command's outputs).
function(ballchain_lcm_python_messages out_dir lcm_gen files_var)
  set(stage ${out_dir}/lcm-gen-stage)
  set(msg_dir ${out_dir}/ballchain/msg)
  set(files ${msg_dir}/__init__.py)
  foreach(lcm_file ${ARGN})
    get_filename_component(type_name ${lcm_file} NAME_WE)
    list(APPEND files ${msg_dir}/${type_name}.py)
  endforeach()
  add_custom_command(
    OUTPUT ${files}
    COMMAND ${CMAKE_COMMAND} -E rm -rf ${stage}
    COMMAND ${CMAKE_COMMAND} -E make_directory ${stage} ${msg_dir}
    COMMAND ${lcm_gen} --python --ppath ${stage} ${ARGN}
    COMMAND ${CMAKE_COMMAND} -E copy_directory ${stage}/ballchain ${msg_dir}
    COMMAND ${CMAKE_COMMAND} -E rm -rf ${stage}
    DEPENDS ${ARGN}
    COMMENT "lcm-gen: Python messages as ballchain.msg"
    VERBATIM)
  set(${files_var} ${files} PARENT_SCOPE)
endfunction()
