// Reading one ContextCapture .osgb with OpenSceneGraph: scene walk, triangles, embedded JPEGs.
// See osgb_file.h for the texture mapping rule.
#include "stages/ingest/osgb/osgb_file.h"
#include "stages/ingest/jpeg_check.h"
#include "stages/ingest/osgb/osgb_stream.h"

#include <osg/CullFace>
#include <osg/Geode>
#include <osg/Geometry>
#include <osg/Image>
#include <osg/MatrixTransform>
#include <osg/NodeVisitor>
#include <osg/PagedLOD>
#include <osg/PrimitiveSet>
#include <osg/Texture>
#include <osg/TriangleIndexFunctor>
#include <osgDB/InputStream>
#include <osgDB/ObjectWrapper>
#include <osgDB/Serializer>
#include <osgDB/Options>
#include <osgDB/ReaderWriter>
#include <osgDB/Registry>
#include <osg/Notify>

#include <cstdlib>

#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include <algorithm>
#include <cmath>
#include <cstring>
#include <fstream>
#include <limits>
#include <map>
#include <mutex>
#include <set>
#include <sstream>

namespace citylod::osgb {

namespace {

// OSG binary header word 0x6C910EA1, little-endian as written on x86 (big-endian files are
// byte-swapped: accepted by the magic check, their textures then fall back to re-encoding).
constexpr unsigned char kOsgbMagic[4] = {0xa1, 0x0e, 0x91, 0x6c};
constexpr unsigned char kOsgbMagicBe[4] = {0x6c, 0x91, 0x0e, 0xa1};

std::uint32_t le32(const std::string& b, std::size_t at) {
  std::uint32_t v = 0;
  for (int i = 3; i >= 0; --i) v = (v << 8) | static_cast<unsigned char>(b[at + std::size_t(i)]);
  return v;
}

/// The osgb plugin and the serializer wrappers are loaded once, before any concurrent read:
/// plugin loading is the part of osgDB whose thread safety we do not want to depend on.
// OSG 3.6's VectorSerializer pushes whatever readObject gives back, null included, and hands the
// list to Geometry::setPrimitiveSetList, which dereferences every entry: a truncated or
// corrupted .osgb segfaulted there (tests/badinput, TruncatedOsgb). This reads the same bytes
// (binary: u32 count, then the objects) but stops at the first failure or null entry and never
// reserves more than the stream can hold.
class SafePrimitiveSetListSerializer
    : public osgDB::VectorSerializer<osg::Geometry, osg::Geometry::PrimitiveSetList> {
 public:
  using Base = osgDB::VectorSerializer<osg::Geometry, osg::Geometry::PrimitiveSetList>;
  SafePrimitiveSetListSerializer()
      : Base("PrimitiveSetList", &osg::Geometry::getPrimitiveSetList, &osg::Geometry::getPrimitiveSetList,
             &osg::Geometry::setPrimitiveSetList, osgDB::BaseSerializer::RW_OBJECT, 0) {}
  bool read(osgDB::InputStream& is, osg::Object& obj) override {
    if (!is.isBinary()) return Base::read(is, obj);
    auto& geometry = static_cast<osg::Geometry&>(obj);
    unsigned int size = 0;
    is >> size;
    if (is.getException() != nullptr) return false;
    osg::Geometry::PrimitiveSetList list;
    for (unsigned int i = 0; i < size; ++i) {
      osg::ref_ptr<osg::PrimitiveSet> value;
      is >> value;
      if (is.getException() != nullptr || !value) return false;
      list.push_back(value);
    }
    if (!list.empty()) geometry.setPrimitiveSetList(list);
    return true;
  }
};

void hardenGeometryWrapper(osgDB::ObjectWrapper* w) {
  if (w == nullptr) return;
  for (auto& ser : w->getSerializerList())
    if (ser.valid() && ser->getName() == "PrimitiveSetList") ser = new SafePrimitiveSetListSerializer;
}

osgDB::ReaderWriter* osgbReaderWriter() {
  static std::once_flag once;
  static osgDB::ReaderWriter* rw = nullptr;
  std::call_once(once, [] {
    // OSG prints its own stream errors (dozens of lines per truncated file) to stderr; every
    // failure also reaches the caller as a diagnostic naming the file, so drop OSG's messages
    // unless CITYLOD_OSG_NOTIFY is set (then OSG's default handler prints them).
    if (!std::getenv("CITYLOD_OSG_NOTIFY")) {
      struct Quiet : osg::NotifyHandler {
        void notify(osg::NotifySeverity, const char*) override {}
      };
      osg::setNotifyHandler(new Quiet);
    }
    auto* reg = osgDB::Registry::instance();
    rw = reg->getReaderWriterForExtension("osgb");
    reg->getReaderWriterForExtension("jpg");
    reg->getReaderWriterForExtension("jpeg");
    reg->getReaderWriterForExtension("png");
    auto* wm = reg->getObjectWrapperManager();
    for (const char* c : {"osg::PagedLOD", "osg::Group", "osg::Geode", "osg::Geometry", "osg::StateSet",
                          "osg::Material", "osg::CullFace", "osg::Texture2D", "osg::Image", "osg::MatrixTransform",
                          "osg::DrawElementsUInt", "osg::DrawElementsUShort", "osg::DrawArrays",
                          "osg::Vec3Array", "osg::Vec2Array", "osg::VertexBufferObject",
                          "osg::ElementBufferObject"})
      wm->findWrapper(c);
    hardenGeometryWrapper(wm->findWrapper("osg::Geometry"));
    hardenOsgWrappers();  // after the Geometry fix: its list gets the count check too
  });
  return rw;
}

struct TriangleSink {
  std::vector<std::uint32_t>* out = nullptr;
  void operator()(unsigned a, unsigned b, unsigned c) {
    out->push_back(a);
    out->push_back(b);
    out->push_back(c);
  }
};

/// Face culling of a geometry as OSG draws it (osg::StateSet GL_CULL_FACE mode, osg::CullFace).
struct Culling {
  bool enabled = false;  // GL's default: both sides drawn
  bool overridden = false;
  osg::CullFace::Mode face = osg::CullFace::BACK;
  bool faceOverridden = false;
};

/// Collects geometry in serialization order. PagedLOD: only inline children (empty file name).
class Collector : public osg::NodeVisitor {
 public:
  struct Piece {
    std::vector<double> positions;
    std::vector<float> uvs;  // OSG convention (t up); flipped later
    std::vector<std::uint32_t> indices;
    const osg::Image* image = nullptr;
    bool textureWithoutImage = false;
    Culling culling;  // as OSG draws this geometry
  };

  Collector() : osg::NodeVisitor(TRAVERSE_ALL_CHILDREN) {
    matrices_.push_back(osg::Matrixd::identity());
    culling_.push_back(Culling{});
  }

  std::vector<Piece> pieces;
  std::vector<const osg::Image*> images;  // unique, serialization order
  std::vector<std::string> childFiles;
  double pixelRange = 0;
  std::string problem;  // first structural problem found

  void apply(osg::Node& node) override {
    if (!enter(node)) return;
    noteStateSet(node.getStateSet());
    culling_.push_back(inherit(culling_.back(), node.getStateSet()));
    traverse(node);
    culling_.pop_back();
    path_.pop_back();
  }

  void apply(osg::Transform& t) override {
    if (!enter(t)) return;
    noteStateSet(t.getStateSet());
    culling_.push_back(inherit(culling_.back(), t.getStateSet()));
    osg::Matrixd m = matrices_.back();
    t.computeLocalToWorldMatrix(m, this);
    matrices_.push_back(m);
    traverse(t);
    matrices_.pop_back();
    culling_.pop_back();
    path_.pop_back();
  }

  void apply(osg::PagedLOD& lod) override {
    if (!enter(lod)) return;
    culling_.push_back(inherit(culling_.back(), lod.getStateSet()));
    struct Leave {
      std::vector<const osg::Node*>& p;
      std::vector<Culling>& c;
      ~Leave() {
        p.pop_back();
        c.pop_back();
      }
    } leave{path_, culling_};
    noteStateSet(lod.getStateSet());
    const unsigned nFiles = lod.getNumFileNames();
    for (unsigned i = 0; i < nFiles; ++i) {
      const std::string& f = lod.getFileName(i);
      if (f.empty()) continue;
      if (std::find(childFiles.begin(), childFiles.end(), f) == childFiles.end()) childFiles.push_back(f);
      if (i < lod.getNumRanges()) {
        const double r = lod.getMinRange(i);
        if (pixelRange == 0 || r < pixelRange) pixelRange = r;
      }
    }
    for (unsigned i = 0; i < lod.getNumChildren(); ++i)
      if (i >= nFiles || lod.getFileName(i).empty()) lod.getChild(i)->accept(*this);
  }

  void apply(osg::Geometry& g) override {
    noteStateSet(g.getStateSet());
    Piece p;
    p.culling = inherit(culling_.back(), g.getStateSet());
    const osg::Array* va = g.getVertexArray();
    if (!va || va->getNumElements() == 0) return;
    const osg::Matrixd& m = matrices_.back();
    const bool identity = m.isIdentity();
    const std::size_t n = va->getNumElements();
    p.positions.resize(3 * n);
    auto put = [&](std::size_t i, osg::Vec3d v) {
      if (!identity) v = v * m;
      p.positions[3 * i] = v.x();
      p.positions[3 * i + 1] = v.y();
      p.positions[3 * i + 2] = v.z();
    };
    if (const auto* v3 = dynamic_cast<const osg::Vec3Array*>(va)) {
      for (std::size_t i = 0; i < n; ++i) put(i, osg::Vec3d((*v3)[i]));
    } else if (const auto* v3d = dynamic_cast<const osg::Vec3dArray*>(va)) {
      for (std::size_t i = 0; i < n; ++i) put(i, (*v3d)[i]);
    } else {
      if (problem.empty()) problem = "vertex array is not Vec3 (float or double)";
      return;
    }
    const osg::Array* ta = g.getTexCoordArray(0);
    if (ta && ta->getNumElements() > 0) {
      if (ta->getNumElements() != n) {
        if (problem.empty())
          problem = "texture coordinate array has " + std::to_string(ta->getNumElements()) + " entries for " +
                    std::to_string(n) + " vertices";
        return;
      }
      p.uvs.resize(2 * n);
      if (const auto* t2 = dynamic_cast<const osg::Vec2Array*>(ta)) {
        for (std::size_t i = 0; i < n; ++i) {
          p.uvs[2 * i] = (*t2)[i].x();
          p.uvs[2 * i + 1] = (*t2)[i].y();
        }
      } else if (const auto* t2d = dynamic_cast<const osg::Vec2dArray*>(ta)) {
        for (std::size_t i = 0; i < n; ++i) {
          p.uvs[2 * i] = float((*t2d)[i].x());
          p.uvs[2 * i + 1] = float((*t2d)[i].y());
        }
      } else {
        p.uvs.clear();
      }
    }
    // DrawArrays and DrawArrayLengths carry a vertex range, not indices: a corrupt one would
    // make the triangle functor below emit billions of indices.
    for (unsigned i = 0; i < g.getNumPrimitiveSets(); ++i) {
      const osg::PrimitiveSet* ps = g.getPrimitiveSet(i);
      long long first = 0, total = 0;
      if (const auto* da = dynamic_cast<const osg::DrawArrays*>(ps)) {
        first = da->getFirst();
        total = da->getCount();
      } else if (const auto* dl = dynamic_cast<const osg::DrawArrayLengths*>(ps)) {
        first = dl->getFirst();
        for (const GLsizei len : *dl) total += len < 0 ? -(1LL << 40) : len;
      } else {
        continue;
      }
      if (first < 0 || total < 0 || first + total > static_cast<long long>(n)) {
        if (problem.empty())
          problem = "a primitive set draws vertices " + std::to_string(first) + " to " + std::to_string(first + total) +
                    " of a vertex array of " + std::to_string(n);
        return;
      }
    }
    osg::TriangleIndexFunctor<TriangleSink> tris;
    tris.out = &p.indices;
    g.accept(tris);
    if (const osg::StateSet* ss = g.getStateSet()) {
      if (const auto* tex = dynamic_cast<const osg::Texture*>(ss->getTextureAttribute(0, osg::StateAttribute::TEXTURE))) {
        p.image = tex->getNumImages() > 0 ? tex->getImage(0) : nullptr;
        if (!p.image || !p.image->data()) {
          p.image = nullptr;
          p.textureWithoutImage = true;
        }
      }
    }
    pieces.push_back(std::move(p));
  }

 private:
  /// Cycles and absurd depths (a corrupt file; the reader refuses the cycles it can see) stop
  /// the walk with a problem instead of recursing for ever.
  bool enter(const osg::Node& node) {
    if (std::find(path_.begin(), path_.end(), &node) != path_.end()) {
      if (problem.empty()) problem = "the scene graph contains a cycle";
      return false;
    }
    if (path_.size() >= 256) {
      if (problem.empty()) problem = "the scene graph is nested deeper than 256 levels";
      return false;
    }
    path_.push_back(&node);
    return true;
  }

  void noteStateSet(const osg::StateSet* ss) {
    if (!ss) return;
    const auto& list = ss->getTextureAttributeList();
    for (const auto& unit : list)
      for (const auto& attr : unit) {
        const auto* tex = dynamic_cast<const osg::Texture*>(attr.second.first.get());
        if (!tex) continue;
        for (unsigned i = 0; i < tex->getNumImages(); ++i) {
          const osg::Image* img = tex->getImage(i);
          if (img && std::find(images.begin(), images.end(), img) == images.end()) images.push_back(img);
        }
      }
  }

  /// GL_CULL_FACE as OSG's state stack resolves it: a state set's mode replaces the inherited
  /// one unless an ancestor set it with OVERRIDE and this one is not PROTECTED. The CullFace
  /// attribute picks the side (BACK when absent, as in GL).
  static Culling inherit(const Culling& parent, const osg::StateSet* ss) {
    if (!ss) return parent;
    Culling c = parent;
    const osg::StateAttribute::GLModeValue mode = ss->getMode(GL_CULL_FACE);
    if (!(mode & osg::StateAttribute::INHERIT) && (!parent.overridden || (mode & osg::StateAttribute::PROTECTED))) {
      c.enabled = (mode & osg::StateAttribute::ON) != 0;
      c.overridden = (mode & osg::StateAttribute::OVERRIDE) != 0;
    }
    if (const auto* cf = dynamic_cast<const osg::CullFace*>(ss->getAttribute(osg::StateAttribute::CULLFACE))) {
      if (!parent.faceOverridden || (ss->getAttributePair(osg::StateAttribute::CULLFACE)->second &
                                     osg::StateAttribute::PROTECTED)) {
        c.face = cf->getMode();
        c.faceOverridden = (ss->getAttributePair(osg::StateAttribute::CULLFACE)->second &
                            osg::StateAttribute::OVERRIDE) != 0;
      }
    }
    return c;
  }

  std::vector<osg::Matrixd> matrices_;
  std::vector<Culling> culling_;
  std::vector<const osg::Node*> path_;
};

/// Re-encodes a decoded osg::Image as JPEG. OSG's row 0 is t = 0 (the bottom as OpenGL sees
/// it), so rows are reversed: the JPEG's first row is the image's top, matching v = 1 - t.
bool reencode(const osg::Image& img, Texture& tex, std::string& why) {
  if (img.getDataType() != GL_UNSIGNED_BYTE) {
    why = "image data type is not 8-bit";
    return false;
  }
  int cvType = 0, code = -1;
  std::uint8_t ch = 0;
  switch (img.getPixelFormat()) {
    case GL_RGB: cvType = CV_8UC3; code = cv::COLOR_RGB2BGR; ch = 3; break;
    case GL_RGBA: cvType = CV_8UC4; code = cv::COLOR_RGBA2BGR; ch = 4; break;
    case GL_BGR: cvType = CV_8UC3; ch = 3; break;
    case GL_LUMINANCE: cvType = CV_8UC1; ch = 1; break;
    default: why = "unsupported image pixel format " + std::to_string(img.getPixelFormat()); return false;
  }
  const int w = img.s(), h = img.t();
  cv::Mat src(h, w, cvType, const_cast<unsigned char*>(img.data()), img.getRowStepInBytes());
  cv::Mat flipped;
  cv::flip(src, flipped, 0);
  cv::Mat bgr;
  if (code >= 0) cv::cvtColor(flipped, bgr, code);
  else bgr = flipped;
  std::vector<unsigned char> buf;
  if (!cv::imencode(".jpg", bgr, buf, {cv::IMWRITE_JPEG_QUALITY, 95})) {
    why = "JPEG encoding failed";
    return false;
  }
  tex.format = ImageFormat::Jpeg;
  tex.width = std::uint32_t(w);
  tex.height = std::uint32_t(h);
  tex.channels = ch == 4 ? 3 : ch;
  tex.bytes.assign(buf.begin(), buf.end());
  return true;
}

}  // namespace

bool jpegInfo(const std::uint8_t* d, std::size_t n, std::uint32_t& width, std::uint32_t& height,
              std::uint8_t& channels) {
  if (n < 4 || d[0] != 0xFF || d[1] != 0xD8) return false;
  std::size_t i = 2;
  while (i + 4 <= n) {
    if (d[i] != 0xFF) return false;
    std::uint8_t m = d[i + 1];
    if (m == 0xFF) {  // fill byte
      ++i;
      continue;
    }
    i += 2;
    if (m == 0xD8 || m == 0x01 || (m >= 0xD0 && m <= 0xD7)) continue;  // no length
    if (m == 0xD9 || m == 0xDA) return false;                          // EOI/SOS before a SOF
    if (i + 2 > n) return false;
    const std::size_t len = std::size_t(d[i]) << 8 | d[i + 1];
    if (len < 2 || i + len > n) return false;
    const bool sof = m >= 0xC0 && m <= 0xCF && m != 0xC4 && m != 0xC8 && m != 0xCC;
    if (sof) {
      if (len < 8) return false;
      height = std::uint32_t(d[i + 3]) << 8 | d[i + 4];
      width = std::uint32_t(d[i + 5]) << 8 | d[i + 6];
      channels = d[i + 7];
      return width > 0 && height > 0;
    }
    i += len;
  }
  return false;
}

std::vector<EmbeddedJpeg> findEmbeddedJpegs(const std::string& b) {
  std::vector<EmbeddedJpeg> out;
  const auto* d = reinterpret_cast<const std::uint8_t*>(b.data());
  std::size_t i = 8;
  while (i + 4 <= b.size()) {
    const void* hit = std::memchr(d + i, 0xFF, b.size() - i);
    if (!hit) break;
    i = std::size_t(static_cast<const std::uint8_t*>(hit) - d);
    if (i + 4 > b.size()) break;
    if (i >= 8 && d[i + 1] == 0xD8 && d[i + 2] == 0xFF) {
      const std::size_t size = le32(b, i - 4);
      const std::uint32_t decision = le32(b, i - 8);
      if (decision == 1 && size >= 4 && i + size <= b.size() && d[i + size - 2] == 0xFF && d[i + size - 1] == 0xD9) {
        EmbeddedJpeg j;
        j.offset = i;
        j.size = size;
        if (jpegInfo(d + i, size, j.width, j.height, j.channels)) {
          out.push_back(j);
          i += size;
          continue;
        }
      }
    }
    ++i;
  }
  return out;
}

std::vector<std::string> scanChildNames(const std::string& b) {
  std::vector<std::string> out;
  std::size_t pos = 0;
  for (;;) {
    const auto hit = b.find(".osgb", pos);
    if (hit == std::string::npos) break;
    pos = hit + 1;
    const std::size_t end = hit + 5;
    // Walk back over printable characters and look for the uint32 length that ends here.
    for (std::size_t start = hit; start >= 4 && hit - start < 4096; --start) {
      const auto c = static_cast<unsigned char>(b[start]);
      if (start < hit && (c < 0x20 || c > 0x7e)) break;
      if (le32(b, start - 4) == end - start) {
        std::string name = b.substr(start, end - start);
        if (std::find(out.begin(), out.end(), name) == out.end()) out.push_back(std::move(name));
        break;
      }
      if (start == 4) break;
    }
  }
  return out;
}

bool readBytes(const std::string& path, std::string& bytes, Diagnostics& diagnostics) {
  std::ifstream in(path, std::ios::binary);
  if (!in) {
    diagnostics.error(path, "cannot open file");
    return false;
  }
  std::ostringstream ss;
  ss << in.rdbuf();
  if (in.bad()) {
    diagnostics.error(path, "read error");
    return false;
  }
  bytes = std::move(ss).str();
  return true;
}

bool readFile(const std::string& path, FileContent& out, Diagnostics& diagnostics, const ReadOptions& options) {
  out = FileContent{};
  std::string bytes;
  if (!readBytes(path, bytes, diagnostics)) return false;
  if (bytes.size() < 16 ||
      (std::memcmp(bytes.data(), kOsgbMagic, 4) != 0 && std::memcmp(bytes.data(), kOsgbMagicBe, 4) != 0)) {
    diagnostics.error(path, bytes.size() < 16 ? "file too short for an OSG binary (" +
                                                    std::to_string(bytes.size()) + " bytes)"
                                              : "not an OSG binary file (bad magic number)");
    return false;
  }
  osgDB::ReaderWriter* rw = osgbReaderWriter();
  if (!rw) {
    diagnostics.error(path, "OpenSceneGraph has no osgb reader plugin (osgdb_osg)");
    return false;
  }
  // Our bounds-checked iterator instead of the plugin's (osgb_stream.h): a corrupt count or
  // length fails the file at once instead of allocating gigabytes or looping over it.
  std::string readError;
  osg::ref_ptr<osg::Node> root = readOsgbScene(bytes, readError);
  if (!root) {
    diagnostics.error(path, "OpenSceneGraph cannot read the file: " + readError);
    return false;
  }

  Collector col;
  root->accept(col);
  if (!col.problem.empty()) {  // before getBound(): OSG's bound computation recurses too
    diagnostics.error(path, col.problem);
    return false;
  }
  const osg::BoundingSphere bs = root->getBound();
  if (bs.valid()) {
    out.center = {bs.center().x(), bs.center().y(), bs.center().z()};
    out.radius = bs.radius();
  }
  out.childFiles = col.childFiles;
  out.pixelRange = col.pixelRange;
  if (!col.problem.empty()) {
    diagnostics.error(path, col.problem);
    return false;
  }

  // Texture per unique image, from the embedded bytes when the mapping verifies.
  bool ok = true;
  std::map<const osg::Image*, std::uint32_t> texOf;
  std::vector<const osg::Image*> used;
  for (const auto& p : col.pieces)
    if (p.image && !texOf.count(p.image)) {
      texOf[p.image] = std::uint32_t(used.size());
      used.push_back(p.image);
    }
  for (const auto* img : used) {
    if (std::uint32_t(img->s()) > options.maxTextureSize || std::uint32_t(img->t()) > options.maxTextureSize) {
      diagnostics.error(path, "texture " + img->getFileName() + " is " + std::to_string(img->s()) + "x" +
                                  std::to_string(img->t()) + ", larger than maxTextureSize " +
                                  std::to_string(options.maxTextureSize));
      ok = false;
    }
  }
  Mesh& mesh = out.mesh;
  mesh.textures.resize(used.size());
  if (options.textures && !used.empty()) {
    const auto jpegs = findEmbeddedJpegs(bytes);
    bool mapped = jpegs.size() == col.images.size();
    for (std::size_t i = 0; mapped && i < jpegs.size(); ++i)
      mapped = jpegs[i].width == std::uint32_t(col.images[i]->s()) &&
               jpegs[i].height == std::uint32_t(col.images[i]->t());
    if (mapped) {
      for (std::size_t i = 0; i < col.images.size(); ++i) {
        auto it = texOf.find(col.images[i]);
        if (it == texOf.end()) continue;
        Texture& t = mesh.textures[it->second];
        const auto& j = jpegs[i];
        t.format = ImageFormat::Jpeg;
        t.width = j.width;
        t.height = j.height;
        t.channels = j.channels;
        t.bytes.assign(bytes.begin() + std::ptrdiff_t(j.offset), bytes.begin() + std::ptrdiff_t(j.offset + j.size));
        std::uint32_t w = 0, h = 0;
        if (const std::string why = checkJpegDecodes(t.bytes.data(), t.bytes.size(), w, h); !why.empty()) {
          diagnostics.error(path, "embedded texture " + col.images[i]->getFileName() +
                                      " (JPEG) cannot be decoded cleanly: " + why);
          ok = false;
        }
        ++out.imagesKept;
      }
    } else {
      diagnostics.info(path, "embedded JPEG streams (" + std::to_string(jpegs.size()) +
                                 ") do not match the decoded images (" + std::to_string(col.images.size()) +
                                 "); textures re-encoded");
      for (std::size_t k = 0; k < used.size(); ++k) {
        std::string why;
        if (!reencode(*used[k], mesh.textures[k], why)) {
          diagnostics.error(path, "texture " + used[k]->getFileName() + ": " + why);
          ok = false;
        }
        ++out.imagesReencoded;
      }
    }
  }

  // Geometry, with the checks of bad input.
  bool anyUv = false;
  for (const auto& p : col.pieces) anyUv = anyUv || !p.uvs.empty();
  std::size_t bad = 0, culledPieces = 0, drawnPieces = 0, hiddenPieces = 0;
  for (auto& p : col.pieces) {
    if (p.indices.empty()) continue;
    if (p.culling.enabled && p.culling.face == osg::CullFace::FRONT_AND_BACK) {
      ++hiddenPieces;  // OSG draws nothing of it
      p.indices.clear();
      continue;
    }
    if (p.culling.enabled && p.culling.face == osg::CullFace::FRONT)  // the back faces are what shows
      for (std::size_t t = 0; t + 2 < p.indices.size(); t += 3) std::swap(p.indices[t + 1], p.indices[t + 2]);
    ++(p.culling.enabled ? culledPieces : drawnPieces);
  }
  if (hiddenPieces)
    diagnostics.warning(path, std::to_string(hiddenPieces) +
                                  " geometries cull both faces (CullFace FRONT_AND_BACK: OSG draws nothing of them); "
                                  "dropped");
  // Double-sided unless every drawn geometry culls a side (a mix draws both: culling the rest
  // would hide what the source shows).
  mesh.doubleSided = drawnPieces > 0 || culledPieces == 0;
  for (const auto& p : col.pieces) {
    const std::size_t n = p.positions.size() / 3;
    const std::size_t base = mesh.vertexCount();
    for (double v : p.positions)
      if (!std::isfinite(v)) {
        diagnostics.error(path, "vertex coordinates are not finite (NaN or infinity)");
        return false;
      }
    for (std::uint32_t i : p.indices)
      if (i >= n) {
        diagnostics.error(path, "triangle index " + std::to_string(i) + " out of range (" + std::to_string(n) +
                                    " vertices)");
        return false;
      }
    if (p.textureWithoutImage) {
      diagnostics.error(path, "a geometry's texture has no image (missing texture)");
      ok = false;
    }
    mesh.positions.insert(mesh.positions.end(), p.positions.begin(), p.positions.end());
    if (anyUv) {
      if (p.uvs.empty()) {
        mesh.uvs.resize(mesh.uvs.size() + 2 * n, 0.0f);
      } else {
        for (std::size_t i = 0; i < n; ++i) {
          const float u = p.uvs[2 * i], v = p.uvs[2 * i + 1];
          if (!std::isfinite(u) || !std::isfinite(v)) ++bad;
          mesh.uvs.push_back(u);
          mesh.uvs.push_back(1.0f - v);
        }
      }
    }
    const std::uint32_t tex = p.image && !p.uvs.empty() ? texOf[p.image] : kNoTexture;
    for (std::uint32_t i : p.indices) mesh.indices.push_back(std::uint32_t(base) + i);
    mesh.faceTexture.insert(mesh.faceTexture.end(), p.indices.size() / 3, tex);
    out.vertexArrayTotal += n;
  }
  if (bad) {
    diagnostics.error(path, std::to_string(bad) + " texture coordinates are not finite");
    ok = false;
  }
  if (mesh.vertexCount() > std::size_t(std::numeric_limits<std::uint32_t>::max())) {
    diagnostics.error(path, "too many vertices for 32-bit indices");
    ok = false;
  }
  return ok;
}

}  // namespace citylod::osgb
