#include "stages/retexture/padding.h"

#include <algorithm>
#include <string>
#include <vector>

#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "stages/retexture/surface_query.h"

namespace citylod::retex {

PaddingFillStats fillAtlasPadding(Mesh& mesh, int jpegQuality, Diagnostics& diagnostics) {
  PaddingFillStats st;
  if (mesh.textures.empty() || !mesh.hasUvs()) return st;
  Diagnostics decode;
  // Kept: texels whose centre is within 0.3 texel of a face (inside it, or on its edge). The
  // ring half a texel outside a chart is filled too: where the producer left it black (no
  // dilation), the fill would otherwise carry that black into every coarser mip level.
  const TextureSampler sampler(mesh, decode, /*fillPadding=*/true, /*keepRadius=*/0.3);
  if (decode.hasErrors()) {
    diagnostics.merge(decode);
    return st;
  }
  st.complete = true;
  for (std::uint32_t t = 0; t < mesh.textures.size(); ++t) {
    Texture& tex = mesh.textures[t];
    st.bytesBefore += tex.bytes.size();
    const std::size_t filled = sampler.filledTexels(t);
    if (filled == 0 || tex.channels == 4 || (tex.format != ImageFormat::Jpeg && tex.format != ImageFormat::Png)) {
      st.complete = st.complete && filled == 0;
      st.bytesAfter += tex.bytes.size();
      continue;
    }
    cv::Mat img = sampler.images()[t];
    if (tex.channels == 1) cv::cvtColor(img, img, cv::COLOR_BGR2GRAY);
    std::vector<unsigned char> buf;
    const bool ok = tex.format == ImageFormat::Jpeg
                        ? cv::imencode(".jpg", img, buf, {cv::IMWRITE_JPEG_QUALITY, std::clamp(jpegQuality, 1, 100)})
                        : cv::imencode(".png", img, buf);
    if (!ok || buf.empty()) {
      diagnostics.error("", "texture " + std::to_string(t) + ": re-encoding after the padding fill failed");
      st.complete = false;
      st.bytesAfter += tex.bytes.size();
      continue;
    }
    tex.bytes.assign(buf.begin(), buf.end());
    st.bytesAfter += tex.bytes.size();
    ++st.texturesFilled;
    st.texelsFilled += filled;
  }
  return st;
}

}  // namespace citylod::retex
