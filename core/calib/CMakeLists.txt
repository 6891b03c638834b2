# core/calib: chessboard camera calibration -- corners, the choice of views,
# coverage, OpenCV's calibrateCamera with outlier views removed, the YAML
# written atomically. The one user of opencv_calib3d; links the tracker
# library for the camera model and its file format.
add_library(digiteyes_calib STATIC
  calibration.cpp
)
target_include_directories(digiteyes_calib PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(digiteyes_calib PUBLIC digiteyes_core opencv_core opencv_imgproc opencv_calib3d)
digiteyes_warnings(digiteyes_calib)
