"""FMU classes (:mod:`.slaves`) and the build that exports them (:mod:`.build`,
``walkassist build``); see ``docs/plant.md``."""
