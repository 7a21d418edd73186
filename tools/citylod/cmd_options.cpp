// `citylod options [--markdown | --json]`: every config key as the options tables describe it
// (engine/core/options.h): key, default, values, meaning, the first phase it enters. The
// README's config table is `citylod options --markdown` (a test compares them).
#include <iostream>
#include <memory>

#include <nlohmann/json.hpp>

#include "engine/config.h"
#include "tools/citylod/commands.h"

namespace {

struct OptionsArgs {
  bool markdown = false;
  bool json = false;
};

citylod::cli::Register regOptions(
    "options", "every config key: default, values, meaning and the first phase it changes (--markdown: the README table)",
    [](CLI::App& sub) -> citylod::cli::Action {
      auto a = std::make_shared<OptionsArgs>();
      sub.add_flag("--markdown", a->markdown, "the README's config table");
      sub.add_flag("--json", a->json, "one JSON object per key");
      return [a] {
        if (a->markdown) {
          std::cout << citylod::configKeysMarkdown();
          return 0;
        }
        if (a->json) {
          nlohmann::json out = nlohmann::json::array();
          for (const auto& k : citylod::configKeys())
            out.push_back({{"key", k.key}, {"default", k.defaultValue}, {"type", k.info.type}, {"range", k.info.range},
                           {"unit", k.info.unit}, {"doc", k.info.doc}, {"phase", citylod::phaseName(k.info.phase)},
                           {"example", k.info.example}});
          std::cout << out.dump(2) << "\n";
          return 0;
        }
        for (const auto& k : citylod::configKeys())
          std::cout << k.key << " = " << (k.defaultValue.empty() ? "(none)" : k.defaultValue) << "  [" << k.info.type
                    << (k.info.range.empty() ? "" : ", " + k.info.range) << "; enters "
                    << citylod::phaseName(k.info.phase) << "]\n";
        return 0;
      };
    });

}  // namespace
