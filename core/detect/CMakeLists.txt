# core/detect: the hand detector (MediaPipe Hands' palm and landmark networks
# on OpenCV's dnn module), its pre- and post-processing, drawing, and the fit
# of the hand model to a detection. The networks and their numbers need only
# Eigen and OpenCV (core, imgproc, dnn); the fit uses the tracker library's
# model and inverse kinematics (digiteyes_core), never the other way round.
add_library(digiteyes_detect STATIC
  detection_fit.cpp
  detector_worker.cpp
  draw_detection.cpp
  guided_tracker.cpp
  hand_detector.cpp
  palm_decode.cpp
)
digiteyes_library(digiteyes_detect detect)
target_link_libraries(digiteyes_detect PUBLIC digiteyes_core Eigen3::Eigen opencv_core opencv_imgproc opencv_dnn Threads::Threads)
digiteyes_warnings(digiteyes_detect)
