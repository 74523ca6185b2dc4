"""The FPGA flow: Yosys synthesis of the hardware, resource counts, Fmax, register packing."""
