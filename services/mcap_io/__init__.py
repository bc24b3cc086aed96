"""The recorder's MCAP files: `writer` (channels, schemas, chunks, sizes), `walk` (record
by record, with limits, resynchronising past damage) and `reader` (info, scan, messages
and recorded tracks for replay, views and ``stare recording``)."""
