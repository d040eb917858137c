# The web player (docs/player.md). `surfstream serve` finds it in the source tree (this directory)
# unless --viewer, $SURFSTREAM_VIEWER_DIR or an installed copy (<prefix>/share/surfstream/viewer)
# is there; `cmake --install` copies the binary and the files files.txt lists (after npm ci).
target_compile_definitions(surfstream PRIVATE
  SURFSTREAM_VIEWER_SOURCE_DIR="${CMAKE_CURRENT_SOURCE_DIR}")
include(GNUInstallDirs)
install(TARGETS surfstream RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR})
set_property(DIRECTORY APPEND PROPERTY CMAKE_CONFIGURE_DEPENDS files.txt)
install(FILES files.txt DESTINATION ${CMAKE_INSTALL_DATADIR}/surfstream/viewer)
file(STRINGS files.txt viewer_files REGEX "^[^#]")
foreach(f IN LISTS viewer_files)
  get_filename_component(d "${f}" DIRECTORY)
  install(FILES ${f} DESTINATION ${CMAKE_INSTALL_DATADIR}/surfstream/viewer/${d} OPTIONAL)
endforeach()
