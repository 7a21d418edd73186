// ingest.fill_padding (stages/retexture/padding.h): the texels outside every chart take the
// charts' colours, the texels a face reads stay, mip levels of the result keep the chart's
// colour where those of the source darken.
#include "stages/retexture/padding.h"

#include <gtest/gtest.h>

#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

using namespace citylod;

namespace {

// One quad chart covering texels [8, 24) x [8, 24) of a 64 x 64 texture, colour (40, 160, 220)
// inside, black padding around it, as ContextCapture writes its atlases.
Mesh chartOnBlack(ImageFormat format, int channels = 3) {
  Mesh m;
  m.positions = {0, 0, 0, 1, 0, 0, 1, 1, 0, 0, 1, 0};
  m.uvs = {8 / 64.f, 24 / 64.f, 24 / 64.f, 24 / 64.f, 24 / 64.f, 8 / 64.f, 8 / 64.f, 8 / 64.f};
  m.indices = {0, 1, 2, 0, 2, 3};
  m.faceTexture = {0, 0};
  cv::Mat img(64, 64, CV_8UC3, cv::Scalar(0, 0, 0));
  img(cv::Rect(8, 8, 16, 16)).setTo(cv::Scalar(220, 160, 40));  // BGR
  if (channels == 1) cv::cvtColor(img, img, cv::COLOR_BGR2GRAY);
  std::vector<unsigned char> buf;
  cv::imencode(format == ImageFormat::Png ? ".png" : ".jpg", img, buf, {cv::IMWRITE_JPEG_QUALITY, 100});
  Texture t;
  t.format = format;
  t.width = t.height = 64;
  t.channels = std::uint8_t(channels);
  t.bytes.assign(buf.begin(), buf.end());
  m.textures.push_back(std::move(t));
  return m;
}

cv::Mat decode(const Texture& t, int flags = cv::IMREAD_COLOR) {
  return cv::imdecode(cv::Mat(1, int(t.bytes.size()), CV_8U, const_cast<std::uint8_t*>(t.bytes.data())), flags);
}

}  // namespace

TEST(PaddingFill, PaddingTakesTheChartsColourAndChartTexelsStay) {
  Mesh m = chartOnBlack(ImageFormat::Png);
  const Mesh before = m;
  Diagnostics d;
  const auto st = retex::fillAtlasPadding(m, 90, d);
  ASSERT_FALSE(d.hasErrors()) << d.summary();
  EXPECT_EQ(st.texturesFilled, 1u);
  EXPECT_GT(st.texelsFilled, 64u * 64u - 20u * 20u) << "everything beyond ~1 texel of the chart";
  EXPECT_EQ(m.uvs, before.uvs);
  EXPECT_EQ(m.indices, before.indices);
  const cv::Mat img = decode(m.textures[0]);
  ASSERT_EQ(img.size(), cv::Size(64, 64));
  // PNG: lossless, so the chart's texels are exactly the source's.
  const cv::Mat src = decode(before.textures[0]);
  EXPECT_EQ(cv::norm(img(cv::Rect(8, 8, 16, 16)), src(cv::Rect(8, 8, 16, 16)), cv::NORM_INF), 0.0);
  // The padding far from the chart is the chart's colour, not black.
  for (const cv::Point p : {cv::Point(0, 0), cv::Point(63, 63), cv::Point(40, 16), cv::Point(16, 50)}) {
    const cv::Vec3b c = img.at<cv::Vec3b>(p);
    EXPECT_NEAR(c[0], 220, 3) << p;
    EXPECT_NEAR(c[1], 160, 3) << p;
    EXPECT_NEAR(c[2], 40, 3) << p;
  }
  // A viewer's fifth mip level (16 x 16 texels a texel) over the chart's corner: the source's
  // averages chart and black, the filled one keeps the chart's colour.
  cv::Mat mipSrc, mipFill;
  cv::resize(src, mipSrc, cv::Size(4, 4), 0, 0, cv::INTER_AREA);
  cv::resize(img, mipFill, cv::Size(4, 4), 0, 0, cv::INTER_AREA);
  EXPECT_LT(mipSrc.at<cv::Vec3b>(0, 0)[0], 80) << "the source's mip level darkens";
  EXPECT_NEAR(mipFill.at<cv::Vec3b>(0, 0)[0], 220, 3);
}

TEST(PaddingFill, JpegIsReencodedGreyStaysGreyAndNoPaddingKeepsTheBytes) {
  Mesh m = chartOnBlack(ImageFormat::Jpeg, 1);
  Diagnostics d;
  const auto st = retex::fillAtlasPadding(m, 90, d);
  ASSERT_FALSE(d.hasErrors()) << d.summary();
  EXPECT_EQ(st.texturesFilled, 1u);
  EXPECT_TRUE(st.complete) << "every texture's padding holds the fill";
  EXPECT_EQ(m.textures[0].format, ImageFormat::Jpeg);
  EXPECT_EQ(m.textures[0].channels, 1);
  const cv::Mat grey = decode(m.textures[0], cv::IMREAD_UNCHANGED);
  EXPECT_EQ(grey.channels(), 1) << "a grey texture stays grey";

  // A chart covering the whole texture: nothing to fill, the bytes stay as they were.
  Mesh full = chartOnBlack(ImageFormat::Jpeg);
  full.uvs = {0, 1, 1, 1, 1, 0, 0, 0};
  const auto bytes = full.textures[0].bytes;
  const auto st2 = retex::fillAtlasPadding(full, 90, d);
  EXPECT_EQ(st2.texturesFilled, 0u);
  EXPECT_TRUE(st2.complete) << "no padding: nothing left unfilled";
  EXPECT_EQ(full.textures[0].bytes, bytes);

  // A texture with alpha keeps its bytes, padding and all: the mesh is not marked filled.
  Mesh alpha = chartOnBlack(ImageFormat::Png, 4);
  const auto alphaBytes = alpha.textures[0].bytes;
  const auto st3 = retex::fillAtlasPadding(alpha, 90, d);
  EXPECT_EQ(st3.texturesFilled, 0u);
  EXPECT_FALSE(st3.complete);
  EXPECT_EQ(alpha.textures[0].bytes, alphaBytes);
}
