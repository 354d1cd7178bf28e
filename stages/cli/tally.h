// `zsnav tally`: one progress line for one stage of a world.mk run. The
// stage processes (`zsnav stage ... --brief`) each print one line to
// stdout, "<stage> <item> made|up-to-date"; make's output is piped here,
// which counts its stage's lines against the stage's item count and
// prints scenes done of total, the rate and the ETA (in place on a
// terminal, every 30 s otherwise), then one summary, "up to date" when
// nothing was made.
#pragma once

namespace zsnav::cli {

int CmdTally(int argc, char** argv);

}  // namespace zsnav::cli
