"""analysis: measures on images and rows (PSNR, SSIM, FLIP, flicker, stability measures, motion blur); NumPy only."""
