/PROG  SCAN001_02
/ATTR
OWNER		= MNEDITOR;
COMMENT		= "golden 2/2";
PROG_SIZE	= 0;
CREATE		= DATE 26-12-16  TIME 09:30:00;
MODIFIED	= DATE 26-12-16  TIME 09:30:00;
FILE_NAME	= ;
VERSION		= 0;
LINE_COUNT	= 12;
MEMORY_SIZE	= 0;
PROTECT		= READ_WRITE;
TCD:  STACK_SIZE	= 0,
      TASK_PRIORITY	= 50,
      TIME_SLICE	= 0,
      BUSY_LAMP_OFF	= 0,
      ABORT_REQUEST	= 0,
      PAUSE_REQUEST	= 0;
DEFAULT_GROUP	= 1,*,*,*,*;
CONTROL_CODE	= 00000000 00000000;
/MN
   1:  !allscan_sim golden ;
   2:  !UT beam X0 Y0 Z793.6mm ;
   3:  UFRAME_NUM=0 ;
   4:  UTOOL_NUM=1 ;
   5:J P[1] 100% FINE ;
   6:  !pass 2 of 2 ;
   7:  DO[1]=ON ;
   8:L P[2] 100mm/sec CNT100 ;
   9:L P[3] 100mm/sec CNT100 ;
  10:L P[4] 100mm/sec FINE ;
  11:  DO[1]=OFF ;
  12:J P[5] 100% FINE ;
/POS
P[1]{
   GP1:
	UF : 0, UT : 1,	
	J1=    10.000000 deg,	J2=    15.000000 deg,	J3=   -18.000000 deg,
	J4=     0.000000 deg,	J5=   -80.000000 deg,	J6=    30.000000 deg
};
P[2]{
   GP1:
	UF : 0, UT : 1,	
	J1=     8.000000 deg,	J2=    15.166667 deg,	J3=   -18.166667 deg,
	J4=     0.000000 deg,	J5=   -79.666667 deg,	J6=    29.333333 deg
};
P[3]{
   GP1:
	UF : 0, UT : 1,	
	J1=     6.000000 deg,	J2=    15.333333 deg,	J3=   -18.333333 deg,
	J4=     0.000000 deg,	J5=   -79.333333 deg,	J6=    28.666667 deg
};
P[4]{
   GP1:
	UF : 0, UT : 1,	
	J1=     4.000000 deg,	J2=    15.500000 deg,	J3=   -18.500000 deg,
	J4=     0.000000 deg,	J5=   -79.000000 deg,	J6=    28.000000 deg
};
P[5]{
   GP1:
	UF : 0, UT : 1,	
	J1=     4.000000 deg,	J2=    12.500000 deg,	J3=   -15.500000 deg,
	J4=     0.000000 deg,	J5=   -79.000000 deg,	J6=    28.000000 deg
};
/END
