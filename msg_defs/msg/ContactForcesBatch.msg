# A batch of consecutive ContactForces samples of one run: what /vrbi/contact_forces carries.
#
# The stream is one sample per simulation step (seq 0, 1, 2, ... consecutive); a writer puts the
# samples it has at one moment into one message (at rate 1 usually one, as fast as possible up
# to the writer's batch limit), so that the per-message costs of the middleware (delivery,
# wake-up, executor) are paid once per batch.  Each sample keeps its own run_id, seq, stamp and
# time_s; the header fields below repeat those of the first sample (same layout as a sample's
# first four fields, so a reader of the raw bytes finds run_id, seq and time_s at the same
# offsets) and say how many follow.
#
# Invariants, checked by every reader that decodes a batch: count == len(samples) >= 1;
# samples[i].seq == seq + i; samples[i].run_id == run_id.  time_s and last_time_s repeat the
# first and the last sample's times, for readers of the raw bytes.

string run_id                   # [-] the run of every sample (RunInfo.run_id, a UUID); first field (read from the raw bytes)
uint64 seq                      # [-] seq of the first sample
builtin_interfaces/Time stamp   # [s, ns] simulation time of the first sample
float64 time_s                  # [s] simulation time of the first sample (same instant as stamp)
uint32 count                    # [-] number of samples in the batch (>= 1)
float64 last_time_s             # [s] simulation time of the last sample

ContactForces[] samples                  # [-] the samples, seq ascending (units: the sample type's)
