// libFuzzer: ContextCapture metadata.xml and the SRS it names (PROJ), stages/ingest/metadata_xml.h.
#include "stages/ingest/metadata_xml.h"
#include "fuzz_util.h"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  const auto p = citylod::fuzz::scratch() / "metadata.xml";
  citylod::fuzz::writeFile(p, data, size);
  citylod::ProductionMetadata md;
  citylod::Diagnostics d;
  if (citylod::parseMetadataXml(p.string(), md, d)) (void)citylod::georeferenceFrom(md, p.string(), d);
  return 0;
}
