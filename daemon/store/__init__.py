"""The folders rths reads and writes: datasets (:mod:`.dataset`) and LSTM models (:mod:`.model`),
each described by a JSON manifest read by one function (:mod:`.manifest`)."""
