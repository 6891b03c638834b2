// Helpers around cv::FileStorage for reading hand-written YAML/JSON parameter
// files: open with messages that name the file and line, and typed field
// access that names the field when it is missing or of the wrong type.
#pragma once

#include <string>
#include <vector>

#include <Eigen/Core>
#include <opencv2/core.hpp>

namespace digiteyes {

// Opens YAML text (the %YAML:1.0 header is added when missing) or a file.
// Throws InputError "<origin>: line N: <what>" on a syntax error.
cv::FileStorage openYamlText(const std::string& text, const std::string& origin);
// Rejects (InputError "<origin>: line N: ...") the shapes of text that make
// OpenCV 4.6's YAML parser hang or overflow its stack instead of failing: a
// second document or "..." end marker, a top level not starting at column 0,
// collections nested deeper than 64 (block levels, "- " entries and keys
// counted over the indentation, plus flow brackets; quotes hide none of them,
// an over-estimate). openYamlText calls it; loaders that open FileStorage
// themselves call it on the text first.
void checkYamlShape(const std::string& text, const std::string& origin);
cv::FileStorage openYamlFile(const std::string& path);
std::string readTextFile(const std::string& path);  // throws InputError if unreadable

// Field access: `where` is a human path like "links[3].joints[0]".
double readNumber(const cv::FileNode& node, const std::string& where);
std::string readString(const cv::FileNode& node, const std::string& where);
std::vector<double> readNumbers(const cv::FileNode& node, const std::string& where,
                                size_t expected = 0);
Eigen::Vector3d readVector3(const cv::FileNode& node, const std::string& where);
// An !!opencv-matrix (an absent node gives an empty Mat). The header is
// checked against the data before OpenCV allocates rows x cols (a small file
// could otherwise ask for gigabytes); errors name `where`.
cv::Mat readMatrix(const cv::FileNode& node, const std::string& where);

}  // namespace digiteyes
