/* The MPS2 with the AN386 FPGA image (Cortex-M4F), as QEMU 7.2 models it (hw/arm/mps2.c). */
MEMORY
{
  /* ZBT SSRAM1, 4 MiB at 0: QEMU loads the image here and the core boots from the vector
     table at address 0. Read-only to the program, like a flash. */
  FLASH : ORIGIN = 0x00000000, LENGTH = 4M
  /* ZBT SSRAM2&3, 4 MiB: .data, .bss, then the stack, which cortex-m-rt starts at the top. */
  RAM : ORIGIN = 0x20000000, LENGTH = 4M
}
